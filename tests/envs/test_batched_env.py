"""The batched env: API and shapes, autoreset with final_obs, success hold, truncation, seeds, bad input."""

from __future__ import annotations

import math

import pytest
import torch

from curiofly.config import SimConfig, VehicleConfig
from curiofly.envs import EPISODE_KEYS, make_env

from .conftest import hover_action, place, place_hovering, quiet_hover, quiet_l2fc


def test_contract_attributes_and_shapes() -> None:
    env = make_env("l2fc", 5, seed=1, compile=False)
    assert (env.num_envs, env.obs_dim, env.act_dim) == (5, 38, 4)
    assert env.device == torch.device("cpu") and env.dtype == torch.float32
    obs, info = env.reset(seed=1)
    assert obs.shape == (5, 38) and obs.dtype == torch.float32 and isinstance(info, dict)
    obs, reward, term, trunc, info = env.step(torch.zeros(5, 4))
    assert obs.shape == (5, 38) and reward.shape == (5,)
    assert term.dtype == torch.bool and trunc.dtype == torch.bool and term.shape == trunc.shape == (5,)
    assert info["final_obs"].shape == (5, 38)
    assert all(v.shape == (5,) for v in info["reward_terms"].values())
    assert set(info["episode"]) == set(EPISODE_KEYS)
    assert all(v.shape == (5,) for v in info["episode"].values())


def test_make_env_rejects_mismatched_config() -> None:
    with pytest.raises(ValueError, match="HoverConfig"):
        make_env("hover", 1, config=quiet_l2fc())
    with pytest.raises(ValueError, match="task"):
        make_env("race", 1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="num_envs"):
        make_env("l2fc", 0)


@pytest.mark.parametrize(
    ("actions", "match"),
    [
        (torch.zeros(3, 4), r"\(2, 4\)"),
        (torch.zeros(2, 3), r"\(2, 4\)"),
        (torch.zeros(2, 4, dtype=torch.int64), r"floating.*\(2, 4\)"),
        (torch.tensor([[0.0, 0.0, 0.0, float("nan")]] * 2), r"\(2, 4\).*finite"),
        (torch.tensor([[0.0, float("inf"), 0.0, 0.0]] * 2), r"\(2, 4\).*finite"),
        ([[0.0] * 4] * 2, r"\(2, 4\)"),
    ],
)
def test_bad_actions_raise_value_error_naming_the_shape(make, actions, match) -> None:
    env = make(quiet_l2fc(), n=2)
    with pytest.raises(ValueError, match=match):
        env.step(actions)


def test_non_finite_actions_change_nothing(make) -> None:
    env = make(quiet_l2fc(), n=2)
    before = env.state
    with pytest.raises(ValueError, match="finite"):
        env.step(torch.tensor([[0.0, 0.0, 0.0, 0.0], [0.0, float("nan"), 0.0, 0.0]]))
    assert env.state is before and int(env.visitation.sum()) == 0
    env.step(torch.zeros(2, 4))
    assert env.state.step.tolist() == [1, 1]


def test_step_before_reset_raises() -> None:
    env = make_env("hover", 1, compile=False)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(torch.zeros(1, 4))


def test_autoreset_returns_fresh_obs_and_keeps_the_final_one(make) -> None:
    env = make(quiet_l2fc(), n=2, seed=3)
    place(env, pos=(0.0, 0.0, 2.0), heading_deg=0.0)
    z = env.state.vehicle.pos[:, 2].clone()
    z[1] = 6.0  # copy 1 crashes on the next step
    env.state = env.state._replace(vehicle=env.state.vehicle._replace(pos=env.state.vehicle.pos.clone()))
    env.state.vehicle.pos[:, 2] = z
    obs, _, term, trunc, info = env.step(torch.zeros(2, 4))
    assert term.tolist() == [False, True] and not trunc.any()
    final = info["final_obs"]
    assert torch.equal(final[0], obs[0])
    assert final[1, 2].item() == pytest.approx(6.0, abs=0.01)  # the crash state
    assert obs[1, 3:9].abs().max() == 0  # a fresh start: at rest
    assert torch.allclose(obs[1, :2], torch.round(env.state.vehicle.pos[1, :2] * 100) / 100)
    assert env.state.step.tolist() == [1, 0]
    ep = info["episode"]
    assert ep["done"].tolist() == [False, True] and int(ep["length"][1]) == 1


def test_success_needs_exactly_200_steps_in_the_goal_region(make) -> None:
    env = make(quiet_l2fc(), n=1)
    place_hovering(env, obstacles=[(-5.0, -5.0), (5.0, 5.0), (-5.0, 5.0)], step=0)
    a = hover_action(env)
    for k in range(1, 200):
        _, reward, term, trunc, _ = env.step(a)
        assert not term.item() and not trunc.item(), k
        assert reward.item() < 20
    assert int(env.state.hold) == 199
    _, reward, term, _, info = env.step(a)
    ep = info["episode"]
    assert term.item() and reward.item() == 500.0
    assert ep["success"].item() and not ep["crashed"].item() and int(ep["length"]) == 200
    assert int(ep["crash_reason"]) == 0
    assert ep["err_x"].item() < 0.01 and ep["err_z"].item() < 0.05 and ep["dist_goal"].item() < 0.05
    assert ep["dist_obstacles"].item() == pytest.approx(math.sqrt(50), abs=0.02)


def test_success_hold_counts_within_the_episode_not_consecutively(make) -> None:
    env = make(quiet_l2fc(hold_steps=3), n=1)
    place_hovering(env, step=0)
    env.step(hover_action(env))
    env.step(hover_action(env))
    assert int(env.state.hold) == 2
    place_hovering(env, pos=(2.0, 0.0, 1.5), hold=2)  # leave the region for one step
    env.step(hover_action(env))
    assert int(env.state.hold) == 2
    place_hovering(env, hold=2)
    _, reward, term, _, info = env.step(hover_action(env))
    assert term.item() and info["episode"]["success"].item()

    env = make(quiet_l2fc(hold_steps=3, hold_consecutive=True), n=1)
    place_hovering(env, pos=(2.0, 0.0, 1.5), hold=2)
    env.step(hover_action(env))
    assert int(env.state.hold) == 0


def test_time_limit_truncates_and_does_not_terminate(make) -> None:
    env = make(quiet_hover(time_limit=5), n=3)
    for k in range(1, 6):
        obs, reward, term, trunc, info = env.step(hover_action(env))
        assert not term.any()
        assert trunc.all() == (k == 5)
    ep = info["episode"]
    assert ep["done"].all() and not ep["crashed"].any() and not ep["success"].any()
    assert (ep["length"] == 5).all() and (env.state.step == 0).all()
    assert not torch.equal(info["final_obs"], obs)


def test_action_repeat_keeps_a_terminal_event_of_the_first_sub_step(make) -> None:
    env = make(quiet_l2fc(action_repeat=2), n=1)
    place(env, pos=(0.0, 0.0, 5.0005), heading_deg=0.0)  # crosses 5 m at once, then falls back below
    ref = make(quiet_l2fc(), n=1)
    ref.state = env.state
    _, ref_reward, ref_term, _, ref_info = ref.step(torch.full((1, 4), -1.0))
    _, reward, term, trunc, info = env.step(torch.full((1, 4), -1.0))
    assert ref_term.item() and term.item() and not trunc.item()
    assert reward.item() == -10.0 and int(info["episode"]["crash_reason"]) == 1
    assert torch.equal(info["final_obs"], ref_info["final_obs"])
    assert int(info["episode"]["length"]) == 1


def test_action_repeat_counts_environment_steps(make) -> None:
    env = make(quiet_hover(action_repeat=2, time_limit=6), n=1)
    place_hovering(env, pos=(1.0, 1.0, 1.5))
    for k in range(1, 4):
        _, reward, term, trunc, info = env.step(hover_action(env))
        assert trunc.item() == (k == 3)
    assert int(info["episode"]["length"]) == 3


def test_action_repeat_reward_is_the_sum_of_the_sub_steps(make) -> None:
    """One step with repeat 2 = two steps with repeat 1 from the same state: rewards and terms add."""
    env = make(quiet_hover(action_repeat=2), n=1)
    place_hovering(env, pos=(1.0, -0.5, 1.2), vel=(0.3, 0.0, 0.2))
    single = make(quiet_hover(), n=1)
    single.state = env.state
    a = hover_action(env) + 0.2
    _, reward, _, _, info = env.step(a)
    steps = [single.step(a) for _ in range(2)]
    assert reward.item() == pytest.approx(sum(s[1].item() for s in steps), rel=1e-5)
    for name, value in info["reward_terms"].items():
        assert value.item() == pytest.approx(sum(s[4]["reward_terms"][name].item() for s in steps), abs=1e-5)
    assert torch.equal(env.state.vehicle.pos, single.state.vehicle.pos)


def test_same_seed_gives_identical_rollouts() -> None:
    def rollout(seed: int) -> list[torch.Tensor]:
        env = make_env("l2fc", 6, seed=seed, compile=False)
        obs, _ = env.reset(seed=seed)
        gen = torch.Generator().manual_seed(99)
        out = [obs]
        for _ in range(60):
            obs, reward, term, trunc, info = env.step(torch.rand(6, 4, generator=gen) * 2 - 1)
            out += [obs, reward, term, trunc, info["final_obs"]]
        return out

    a, b, c = rollout(7), rollout(7), rollout(8)
    assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True))
    assert not torch.equal(a[0], c[0])


def test_a_noise_seed_redraws_the_motor_noise_and_keeps_the_spawns() -> None:
    def rollout(noise_seed: int | None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        env = make_env("l2fc", 3, compile=False)
        start, _ = env.reset(seed=7, noise_seed=noise_seed)
        pool = env._pool.clone()
        for _ in range(30):  # hovering thrust: the episodes run on, and only the noise moves them apart
            obs, *_ = env.step(torch.full((3, 4), 0.1))
        return start, pool, obs

    own, same, other = rollout(None), rollout(3), rollout(4)
    again = rollout(3)
    assert torch.equal(own[0], same[0]) and torch.equal(
        own[1], other[1]
    )  # the seed's spawns, all later ones too
    assert torch.equal(same[2], again[2])  # a noise seed is reproducible
    assert not torch.equal(own[2], same[2]) and not torch.equal(same[2], other[2])


def test_a_state_saved_with_another_pool_size_continues_exactly() -> None:
    # The pool size is a buffer size (training envs took a larger one): a checkpoint's env state brings
    # its own, so a run saved with the env's default resumes into a training env and steps exactly as
    # before, refills and motor-noise blocks included (random actions end episodes every ~20 steps; 80
    # steps > both sizes).
    from curiofly.config import L2FCConfig
    from curiofly.envs.batched import BatchedQuadEnv
    from curiofly.train.trainer import TRAINING_POOL_SIZE

    old = BatchedQuadEnv(L2FCConfig(), 4, seed=3, compile=False, pool_size=16)
    old.reset(seed=3)
    gen = torch.Generator().manual_seed(0)
    actions = [torch.rand(4, 4, generator=gen) * 2 - 1 for _ in range(100)]
    for a in actions[:20]:
        old.step(a)
    resumed = make_env("l2fc", 4, compile=False, pool_size=TRAINING_POOL_SIZE)
    assert TRAINING_POOL_SIZE != 16
    resumed.load_state_dict(old.state_dict())
    assert resumed.pool_size == 16
    for a in actions[20:]:
        x, y = old.step(a), resumed.step(a)
        assert all(torch.equal(p, q) for p, q in zip(x[:4], y[:4], strict=True))
        assert torch.equal(x[4]["final_obs"], y[4]["final_obs"])


def test_reset_with_the_same_seed_reproduces_the_episode(make) -> None:
    env = make(quiet_l2fc(), n=4, seed=0)
    first, _ = env.reset(seed=21)
    env.step(torch.zeros(4, 4))
    second, _ = env.reset()  # unseeded: the next episodes
    again, _ = env.reset(seed=21)
    assert torch.equal(first, again) and not torch.equal(first, second)


def test_constructor_seed_is_used_by_the_first_reset() -> None:
    a, _ = make_env("l2fc", 2, seed=5, compile=False).reset()
    b, _ = make_env("l2fc", 2, compile=False).reset(seed=5)
    assert torch.equal(a, b)


def test_visitation_counts_each_step_in_its_cell(make) -> None:
    env = make(quiet_l2fc(), n=1)
    env.reset_visitation()
    assert env.visitation.shape == (200, 200) and env.visitation.sum() == 0
    place_hovering(env, pos=(0.05, -0.05, 1.5))
    for _ in range(3):
        env.step(hover_action(env))
    assert int(env.visitation[100, 99]) == 3 and int(env.visitation.sum()) == 3
    place_hovering(env, pos=(-9.97, 9.95, 1.5))
    env.step(hover_action(env))
    assert int(env.visitation[0, 199]) == 1
    env.reset_visitation()
    assert env.visitation.sum() == 0


def test_full_throttle_from_a_ground_spawn_reaches_about_22_cm_at_step_21(make) -> None:
    # SPEC §3's golden check: the whole pipeline (motor layer, motor model, physics, ground, grace period).
    env = make(quiet_l2fc(ground_spawn_probability=1.0), n=1)
    assert env.state.vehicle.pos[0, 2].item() == pytest.approx(0.1)
    for k in range(1, 22):
        _, _, term, _, _ = env.step(torch.ones(1, 4))
        assert not term.item(), k
    assert env.state.vehicle.pos[0, 2].item() == pytest.approx(0.22, abs=0.01)


def test_landing_gear_holds_the_body_origin_at_the_vehicles_rest_height(make) -> None:
    # SPEC §1: resting, the gear holds the body origin at z = 0.1 m; a vehicle constant, not a task's.
    idle = torch.full((1, 4), -1.0)  # 150 rad/s: far below hover
    env = make(quiet_l2fc(ground_spawn_probability=1.0, grace_steps=100), n=1)
    for _ in range(20):
        env.step(idle)
    assert env.state.vehicle.pos[0, 2].item() == pytest.approx(0.1)
    assert env.state.vehicle.vel.abs().max().item() == 0.0
    bare = make(quiet_l2fc(ground_spawn_probability=1.0, grace_steps=100), n=1,
                vehicle=VehicleConfig(ground_rest_height=0.0))  # fmt: skip
    for _ in range(20):
        bare.step(idle)
    assert bare.state.vehicle.pos[0, 2].item() < 0.05  # drops towards the simulator's plane at z = 0
    assert not hasattr(quiet_l2fc(), "ground_rest_height")


def test_episode_metrics_are_means_over_the_episode(make) -> None:
    env = make(quiet_hover(time_limit=4), n=1)
    place_hovering(env, pos=(1.0, -2.0, 1.0))
    for _ in range(4):
        _, reward, _, trunc, info = env.step(hover_action(env))
    ep = info["episode"]
    assert trunc.item()
    assert ep["err_x"].item() == pytest.approx(1.0, abs=1e-3) and ep["err_y"].item() == pytest.approx(
        2.0, abs=1e-3
    )
    assert ep["err_z"].item() == pytest.approx(0.5, abs=1e-3)
    assert ep["dist_goal"].item() == pytest.approx(math.sqrt(1 + 4 + 0.25), abs=1e-3)
    assert ep["err_roll"].item() < 1e-3 and ep["err_pitch"].item() < 1e-3
    assert math.isnan(ep["dist_obstacles"].item())  # no obstacles in Hover


def test_compile_is_on_from_256_copies_unless_told() -> None:
    assert make_env("hover", 256, compile=None).compiled
    assert not make_env("hover", 255, compile=None).compiled
    assert not make_env("hover", 256, compile=False).compiled
    assert make_env("hover", 2, sim=SimConfig(compile=True)).compiled  # the sim's knob, when not told
    assert not make_env("hover", 2, sim=SimConfig(compile=True), compile=False).compiled


def test_a_failing_compiler_falls_back_to_eager_with_a_warning() -> None:
    env = make_env("hover", 2, compile=True, config=quiet_hover())
    env.reset(seed=0)

    def broken(*args):
        raise RuntimeError("no C++ compiler")

    env._core = broken
    with pytest.warns(UserWarning, match="running eager"):
        obs, *_ = env.step(torch.zeros(2, 4))
    assert not env.compiled and obs.shape == (2, 38)
