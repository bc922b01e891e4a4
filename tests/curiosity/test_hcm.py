"""HCM behind the curiosity interface: shapes, masking, carry-over, novelty, schedule, checkpoints."""

from __future__ import annotations

import io
import math
import threading

import pytest
import torch

from curiofly.curiosity import HCM, CuriosityBlock, HCMConfig

SMALL = dict(
    segment_length=4,
    ensemble_size=2,
    hidden=32,
    buffer_size=512,
    batch_size=32,
    train_steps=5,
    compute_dtype="float32",
    background_training="off",
    complete_bonus=False,  # block-aligned r_int; the held-over alignment is tested in test_hcm_complete.py
)


def make_block(t: int, n: int, seed: int = 0, offset: float = 0.0, ends: dict[int, list[int]] | None = None):
    """Smooth flight-like observations (positions a random walk around ``offset``), r_ext > 0 from them."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(t + 1, n, 38, generator=g).cumsum(0) * 0.05
    obs[..., :3] += offset
    rewards = 1.0 + 0.1 * obs[:-1, :, :3].pow(2).sum(-1)
    terminated = torch.zeros(t, n, dtype=torch.bool)
    for copy, steps in (ends or {}).items():
        terminated[steps, copy] = True
    return CuriosityBlock(
        obs[:-1],
        torch.randn(t, n, 4, generator=g),
        obs[1:],
        rewards,
        terminated,
        torch.zeros(t, n, dtype=torch.bool),
    )


def test_shapes_dtypes_and_metrics_for_several_copies() -> None:
    hcm = HCM(HCMConfig(**SMALL), obs_dim=38, act_dim=4, num_envs=3, device="cpu", seed=0)
    block = make_block(40, 3)
    r = hcm.intrinsic_reward(block)
    assert r.shape == (40, 3) and r.dtype == torch.float32
    assert torch.isfinite(r).all() and (r >= 0).all() and r.sum() > 0
    hcm.observe(block)
    assert len(hcm.buffer) == 3 * (40 - 2 * 4 + 1)  # first rollout: centres n ... T - n of each copy
    metrics = hcm.update(0)
    assert all(isinstance(v, float) for v in metrics.values())
    for key in (
        "r_int_mean",
        "r_int_max",
        "bonus_a_mean",
        "bonus_a_max",
        "bonus_b_mean",
        "bonus_b_max",
        "inverse_loss_a",
        "forward_loss_a",
        "inverse_loss_b",
        "forward_loss_b",
        "train_inverse_loss_a",
        "train_forward_loss_b",
        "centre_fraction",
        "time_s",
        "buffer_segments",
        "trained",
    ):
        assert key in metrics
    assert metrics["trained"] == 1.0 and math.isfinite(metrics["train_forward_loss_a"])
    assert metrics["centre_fraction"] == pytest.approx(33 / 40)


def test_no_segment_crosses_an_episode_boundary() -> None:
    # Copy 0's episodes last 6 steps (< 2n = 8): it has no valid segment, so no bonus at all.
    ends = {0: [5, 11, 17, 23, 29]}
    block = make_block(30, 2, ends=ends)
    hcm = HCM(HCMConfig(**SMALL), obs_dim=38, act_dim=4, num_envs=2, device="cpu", seed=0)
    r = hcm.intrinsic_reward(block)
    assert (r[:, 0] == 0).all() and (r[1:, 1] > 0).all()  # copy 1: centres 4 ... 26 spread to 1 ... 29
    hcm.observe(block)
    assert len(hcm.buffer) == 30 - 8 + 1  # copy 1's centres only
    crossing = HCM(HCMConfig(**SMALL, cross_episodes=True), 38, 4, 2, "cpu", seed=0)
    assert (crossing.intrinsic_reward(block)[4:26, 0] > 0).all()  # the authors' segments run across resets


def test_carry_over_makes_rollouts_seamless() -> None:
    """Two rollouts in a row give the second rollout the same r_int as one long rollout would."""
    first, second = make_block(30, 2, seed=1), make_block(25, 2, seed=2)
    joined = CuriosityBlock(*(torch.cat([a, b]) for a, b in zip(first, second, strict=True)))
    hcm = HCM(HCMConfig(**SMALL), 38, 4, 2, "cpu", seed=3)
    hcm.intrinsic_reward(first)
    hcm.observe(first)
    r_second = hcm.intrinsic_reward(second)
    hcm.observe(second)
    long = HCM(HCMConfig(**SMALL), 38, 4, 2, "cpu", seed=3).intrinsic_reward(joined)
    torch.testing.assert_close(r_second, long[30:])
    assert len(hcm.buffer) == 2 * (30 - 7) + 2 * 25  # after the first rollout, every step is a centre once
    assert hcm.update(1)["centre_fraction"] == pytest.approx(1.0)


def test_novelty_decays_for_trained_segments() -> None:
    cfg = HCMConfig(
        **{**SMALL, "train_steps": 300, "batch_size": 64, "learning_rate": 1e-3, "carry_over": False}
    )
    hcm = HCM(cfg, 38, 4, 2, "cpu", seed=0)
    seen, unseen = make_block(60, 2, seed=4), make_block(60, 2, seed=5, offset=3.0)
    before = hcm.intrinsic_reward(seen).mean()
    hcm.observe(seen)
    hcm.update(0)
    after_seen, after_unseen = hcm.intrinsic_reward(seen).mean(), hcm.intrinsic_reward(unseen).mean()
    assert after_seen < 0.3 * before
    assert after_seen < 0.2 * after_unseen


def test_schedule_trains_every_train_every_updates() -> None:
    hcm = HCM(HCMConfig(**{**SMALL, "train_every": 2, "train_steps": 1}), 38, 4, 1, "cpu", seed=0)
    block = make_block(20, 1)
    hcm.intrinsic_reward(block)
    hcm.observe(block)
    trained = [hcm.update(k)["trained"] for k in range(5)]
    assert trained == [1.0, 0.0, 1.0, 0.0, 1.0]
    assert math.isnan(hcm.update(1)["train_inverse_loss_a"])


def test_bonus_flags_combine_losses_as_specified() -> None:
    block = make_block(20, 1)
    base = HCM(HCMConfig(**SMALL), 38, 4, 1, "cpu", seed=0)
    code = HCM(
        HCMConfig(**SMALL, bonus_form="code", ensemble_average="first", alpha=1.0), 38, 4, 1, "cpu", seed=0
    )
    seq = base._sequence(block)
    rows = seq.rows[7:15, 0]  # the first valid window of the first rollout (the carry is empty)
    back, fwd = rows[:4].unsqueeze(0), rows[4:].unsqueeze(0)
    la, lb = base.nets.losses(back.unsqueeze(0), fwd.unsqueeze(0), 4)
    paper = 2.4 * torch.cat([0.3 * la.inverse + 0.7 * la.forward, 0.3 * lb.inverse + 0.7 * lb.forward]).mean(
        0
    )
    torch.testing.assert_close(base.segment_bonus(back, fwd).total, paper)
    first = 0.5 * (la.inverse[0] + la.forward[0] + lb.inverse[0] + lb.forward[0])
    torch.testing.assert_close(code.segment_bonus(back, fwd).total, first)


def test_reward_segment_variants() -> None:
    block = make_block(12, 1, ends={0: [9]})
    paper = HCM(HCMConfig(**SMALL), 38, 4, 1, "cpu", seed=0)
    code = HCM(HCMConfig(**SMALL, reward_segment="code"), 38, 4, 1, "cpu", seed=0)
    gamma_paper = paper._sequence(block).rows[7:, 0, 12]
    gamma_code = code._sequence(block).rows[7:, 0, 12]
    torch.testing.assert_close(gamma_paper, block.rewards[:, 0])
    expected = torch.zeros(12)
    expected[9] = block.rewards[9, 0]  # only the episode-ending step's reward
    torch.testing.assert_close(gamma_code, expected)
    assert code.config.reward_offset == 2 and paper.config.reward_offset == 4
    scaled = HCM(HCMConfig(**SMALL, reward_segment_scale=0.025), 38, 4, 1, "cpu", seed=0)
    torch.testing.assert_close(scaled._sequence(block).rows[7:, 0, 12], 0.025 * block.rewards[:, 0])


def test_save_load_round_trip() -> None:
    cfg = HCMConfig(**SMALL)
    a = HCM(cfg, 38, 4, 2, "cpu", seed=0)
    for k in range(3):
        block = make_block(25, 2, seed=10 + k)
        a.intrinsic_reward(block)
        a.observe(block)
        a.update(k)
    buf = io.BytesIO()
    torch.save(a.state_dict(), buf)
    buf.seek(0)
    b = HCM(cfg, 38, 4, 2, "cpu", seed=99)
    b.load_state_dict(torch.load(buf, weights_only=True))
    probe = make_block(25, 2, seed=20)
    torch.testing.assert_close(b.intrinsic_reward(probe), a.intrinsic_reward(probe))
    for module in (a, b):
        module.observe(probe)
        module.update(4)  # trains: same minibatches from the restored generator and buffer
    for pa, pb in zip(a.nets.parameters(), b.nets.parameters(), strict=True):
        torch.testing.assert_close(pa, pb)
    with pytest.raises(ValueError, match="carry"):
        HCM(cfg, 38, 4, 3, "cpu", seed=0).load_state_dict(a.state_dict())


def test_default_config_shapes_without_long_training() -> None:
    hcm = HCM(HCMConfig(train_steps=1), obs_dim=38, act_dim=4, num_envs=2, device="cpu", seed=0)
    assert hcm.config.segment_length == 100 and hcm.nets.features == 400
    block = make_block(260, 2)
    r = hcm.intrinsic_reward(block)
    # r_int is returned for steps -198 ... 61 (lookahead 2n - 2); centres 100 ... 160 spread to steps 1 ...
    assert hcm.lookahead == 198 and r.shape == (260, 2) and (r[:199] == 0).all() and (r[199:] > 0).all()
    hcm.observe(block)
    assert len(hcm.buffer) == 2 * 61  # centres 100 ... 160
    assert hcm.update(0)["trained"] == 1.0


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("segment_length", 5, "segment_length"),
        ("kappa", 1.0, "kappa"),
        ("alpha", -1.0, "alpha"),
        ("beta", 1.5, "beta"),
        ("reward_segment", "both", "reward_segment"),
        ("round_decimals", 9, "round_decimals"),
        ("compute_dtype", "float16", "compute_dtype"),
        ("buffer_size", 0, "buffer_size"),
    ],
)
def test_config_rejects_values_out_of_range(field: str, value: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        HCMConfig(**{field: value})


def test_obs_too_short_for_the_state_indices() -> None:
    with pytest.raises(ValueError, match="state_indices"):
        HCM(HCMConfig(**SMALL), obs_dim=10, act_dim=4, num_envs=1, device="cpu", seed=0)


def test_bfloat16_bonus_matches_float32() -> None:
    """bfloat16 matmuls (the fast path on CPUs with AMX) keep the bonus within 1% of float32."""
    block = make_block(80, 2, seed=6, offset=6.0)  # positions of several metres: the sensitive case
    cfg = {**SMALL, "segment_length": 10, "hidden": 64}
    exact = HCM(HCMConfig(**cfg), 38, 4, 2, "cpu", seed=0).intrinsic_reward(block)
    fast = HCM(HCMConfig(**{**cfg, "compute_dtype": "bfloat16"}), 38, 4, 2, "cpu", seed=0).intrinsic_reward(
        block
    )
    torch.testing.assert_close(fast, exact, rtol=1e-2, atol=1e-6)


def test_old_boolean_background_setting_is_read_as_a_mode() -> None:
    assert HCMConfig(background_training=False).background_training == "off"  # type: ignore[arg-type]
    assert HCMConfig(background_training=True).background_training == "exact"  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="background_training"):
        HCMConfig(background_training="sometimes")  # type: ignore[arg-type]


def test_alpha_zero_is_the_two_head_control() -> None:
    """alpha = 0: HCM still trains and V_C still learns, but r_int is exactly 0 (the grid's control arm)."""
    cfg = HCMConfig(**{**SMALL, "alpha": 0.0, "train_every": 1, "train_steps": 1})
    hcm = HCM(cfg, 38, 4, 1, "cpu", seed=0)
    block = make_block(20, 1)
    r_int = hcm.intrinsic_reward(block)
    hcm.observe(block)
    assert hcm.update(0)["trained"] == 1.0
    assert torch.count_nonzero(r_int) == 0


def _trained_twice(train_threads: int, lent: bool = True) -> tuple[HCM, list[dict[str, float]]]:
    """An HCM trained twice on the same blocks, with a clip that bites (each kind clipped on its own)."""
    cfg = HCMConfig(**{**SMALL, "train_every": 1, "compute_dtype": "bfloat16"}, grad_clip=1e-2)
    hcm = HCM(cfg, obs_dim=38, act_dim=4, num_envs=2, device="cpu", seed=4, train_threads=train_threads)
    hcm.lend_caller_core(lent)
    logs = []
    for k in range(2):
        hcm.observe(make_block(30, 2, seed=50 + k))
        logs.append({key: v for key, v in hcm.update(k).items() if key.startswith("train_")})
    return hcm, logs


@pytest.mark.parametrize("lent", [True, False])
def test_training_on_two_threads_gives_the_numbers_of_one(lent: bool) -> None:
    """A on a worker thread and B on the caller's (``lent``), or both on the caller's (not lent): the
    same operations, so the same weights, Adam state and losses, bit for bit."""
    one, logs_one = _trained_twice(1)
    two, logs_two = _trained_twice(2, lent)
    assert logs_one == logs_two and all(math.isfinite(v) for log in logs_one for v in log.values())
    for name, p in one.nets.state_dict().items():
        assert torch.equal(p, two.nets.state_dict()[name]), name
    state_one, state_two = one.optimiser.state_dict()["state"], two.optimiser.state_dict()["state"]
    for i, s in state_one.items():
        assert torch.equal(s["exp_avg_sq"], state_two[i]["exp_avg_sq"]), i
    assert torch.equal(one.generator.get_state(), two.generator.get_state())  # the same draws, in order


def test_two_threads_split_the_steps_only_while_the_caller_core_is_lent(monkeypatch) -> None:
    hcm = HCM(HCMConfig(**SMALL), obs_dim=38, act_dim=4, num_envs=2, device="cpu", seed=0, train_threads=2)
    hcm.observe(make_block(30, 2))
    threads: list[str] = []
    step = hcm._kind_step

    def recording(kind, *args):
        threads.append(f"{kind}:{threading.current_thread().name}")
        return step(kind, *args)

    monkeypatch.setattr(hcm, "_kind_step", recording)
    hcm.update(0)  # lent by default: a module trained on the caller's thread ('off')
    here = threading.current_thread().name
    assert sorted(set(threads)) == sorted({f"a:{hcm._kind_worker._thread_name_prefix}_0", f"b:{here}"})
    threads.clear()
    hcm.lend_caller_core(False)
    hcm.update(2)
    assert set(threads) == {f"a:{here}", f"b:{here}"}
    with pytest.raises(ValueError, match="train_threads"):
        HCM(HCMConfig(**SMALL), obs_dim=38, act_dim=4, num_envs=2, device="cpu", seed=0, train_threads=3)
