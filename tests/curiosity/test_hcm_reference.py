"""HCM's spread, segment validity, κ, 1/n and β against a plain, loop-based reading of SPEC §7.

The reference below is written from the SPEC alone, on a tiny case (n = 4, N = 2, T = 20) with
terminated *and* truncated episode ends inside the block:

- a centre e needs the 2n-step window e - n ... e + n - 1 inside the block and, unless segments may
  cross episodes, inside one episode: no episode ends at steps e - n ... e + n - 2 (an end on the
  window's last step leaves all its states in one episode);
- the bonus b_e of a valid centre adds κ^|x| b_e / n (or κ^|x| b_e without the 1/n) to r_int at
  e + x for |x| < n, dropping what falls outside the block.

Only the within-block logic is pinned here. Centres among a block's last n - 1 steps have no future
in the block yet; how they are scored (today: with the next rollout, via the carry) is the run
loop's business, so the comparisons that touch the block's last 2n - 2 steps are kept apart below
(``TAIL``) and marked as today's behaviour.
"""

from __future__ import annotations

import pytest
import torch

from curiofly.curiosity import HCM, CuriosityBlock, HCMConfig
from curiofly.curiosity.hcm import HCMBonus

T, N, n = 20, 2, 4
HEAD = slice(0, T - 2 * n + 2)  # steps no centre of the block's last n - 1 steps can reach
TAIL = slice(T - 2 * n + 2, T)
TERMINATED = {(16, 0), (10, 1)}  # (step, copy)
TRUNCATED = {(7, 0)}

SMALL = dict(
    segment_length=n,
    ensemble_size=2,
    hidden=16,
    buffer_size=256,
    batch_size=16,
    train_steps=1,
    compute_dtype="float32",
    background_training="off",
    complete_bonus=False,  # the block's own steps (TAIL: short of the next block's centres); the held-over
    # alignment is checked against one pass over the whole stream in test_hcm_complete.py
)


def block(seed: int = 0) -> CuriosityBlock:
    """obs[t, c, 0] = t + 100 c (so a window's rows tell where it was cut), the rest random."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(T + 1, N, 38, generator=g) * 0.3
    obs[:, :, 0] = torch.arange(T + 1, dtype=torch.float32)[:, None] + 100.0 * torch.arange(N)
    rewards = torch.rand(T, N, generator=g)
    terminated = torch.zeros(T, N, dtype=torch.bool)
    truncated = torch.zeros(T, N, dtype=torch.bool)
    for t, c in TERMINATED:
        terminated[t, c] = True
    for t, c in TRUNCATED:
        truncated[t, c] = True
    return CuriosityBlock(obs[:-1], torch.zeros(T, N, 4), obs[1:], rewards, terminated, truncated)


def reference_r_int(bonus_of, ends, kappa: float, divide_by_n: bool, cross_episodes: bool) -> torch.Tensor:
    """SPEC §7, literally: loop over copies and centres, check the window, spread with κ^|x| (/ n)."""
    r = [[0.0] * N for _ in range(T)]
    for c in range(N):
        for e in range(n, T - n + 1):  # window e - n ... e + n - 1 inside the block
            if not cross_episodes and any((s, c) in ends for s in range(e - n, e + n - 1)):
                continue
            b = bonus_of(c, e)
            for x in range(-(n - 1), n):
                if 0 <= e + x < T:
                    r[e + x][c] += b * kappa ** abs(x) / (n if divide_by_n else 1)
    return torch.tensor(r)


def window_bonus(back: torch.Tensor, fwd: torch.Tensor) -> HCMBonus:
    """A known function of the window in place of the networks: 1 + 0.01 back[0].x + 0.001 fwd[-1].x."""
    total = 1.0 + 0.01 * back[:, 0, 0] + 0.001 * fwd[:, -1, 0]
    return HCMBonus(total, total, total, total, total, total, total)


def window_bonus_of(c: int, e: int) -> float:
    return 1.0 + 0.01 * (e - n + 100 * c) + 0.001 * (e + n - 1 + 100 * c)


@pytest.mark.parametrize(
    ("kappa", "divide_by_n", "cross_episodes", "carry_over"),
    [(0.8, True, False, True), (0.6, False, False, False), (0.8, True, True, True)],
)
def test_spread_and_validity_match_the_reference(kappa, divide_by_n, cross_episodes, carry_over) -> None:
    cfg = HCMConfig(
        **SMALL, kappa=kappa, spread_divide_by_n=divide_by_n, cross_episodes=cross_episodes,
        carry_over=carry_over,
    )  # fmt: skip
    hcm = HCM(cfg, obs_dim=38, act_dim=4, num_envs=N, device="cpu", seed=0)
    hcm.segment_bonus = window_bonus  # type: ignore[method-assign]
    got = hcm.intrinsic_reward(block())
    expected = reference_r_int(window_bonus_of, TERMINATED | TRUNCATED, kappa, divide_by_n, cross_episodes)
    torch.testing.assert_close(got[HEAD], expected[HEAD])
    torch.testing.assert_close(got[TAIL], expected[TAIL])  # today: the last n - 1 centres wait a rollout


def test_a_time_limit_cuts_segments_like_a_crash() -> None:
    """Copy 0's first episode is truncated at step 7: 8 steps, so exactly one centre (e = 4) is valid
    before it; a window across step 7 would mix two episodes."""
    hcm = HCM(HCMConfig(**SMALL, kappa=0.8), 38, 4, N, "cpu", seed=0)
    centres: list[tuple[int, int]] = []

    def record(back: torch.Tensor, fwd: torch.Tensor) -> HCMBonus:
        copy = (back[:, 0, 0] // 100).long()
        centres.extend(zip(copy.tolist(), (back[:, 0, 0] - 100 * copy + n).long().tolist(), strict=True))
        return window_bonus(back, fwd)

    hcm.segment_bonus = record  # type: ignore[method-assign]
    hcm.intrinsic_reward(block())
    assert sorted(e for c, e in centres if c == 0) == [4, 12, 13]
    assert sorted(e for c, e in centres if c == 1) == [4, 5, 6, 7, 15, 16]


def test_network_bonus_of_the_windows_cut_from_the_block_matches_the_reference() -> None:
    """With the real networks: each centre's bonus is `segment_bonus` of the rows the SPEC names
    (ζ_back = s_{e-n..e-1}, ζ_fwd = s_{e..e+n-1}, Γ = r_ext over ζ_fwd's steps), cut here by hand."""
    cfg = HCMConfig(**SMALL, kappa=0.8)
    hcm = HCM(cfg, 38, 4, N, "cpu", seed=0)
    b = block(seed=1)
    states = b.obs[..., list(cfg.state_indices)].round(decimals=2)  # (T, N, 12)
    rows = torch.cat([states, b.rewards[..., None], torch.ones(T, N, 1)], -1)  # (T, N, 14)

    def bonus_of(c: int, e: int) -> float:
        back, fwd = rows[e - n : e, c][None], rows[e : e + n, c][None]
        return float(hcm.segment_bonus(back, fwd).total[0])

    expected = reference_r_int(bonus_of, TERMINATED | TRUNCATED, 0.8, True, False)
    got = hcm.intrinsic_reward(b)
    torch.testing.assert_close(got[HEAD], expected[HEAD], rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(got[TAIL], expected[TAIL], rtol=1e-4, atol=1e-6)  # today's behaviour
    assert (got[HEAD] > 0).any()


def test_training_loss_weights_inverse_by_one_minus_beta_and_forward_by_beta(monkeypatch) -> None:
    """Each network trains on mean over its minibatch of (1 - β) L_I + β L_F: the gradients the
    optimiser steps with equal those of that loss, recomputed on the same segments."""
    beta = 0.25
    cfg = HCMConfig(**{**SMALL, "grad_clip": 1e9}, beta=beta)  # a clip that never bites
    hcm = HCM(cfg, 38, 4, N, "cpu", seed=0)
    b = block(seed=2)
    hcm.observe(b)
    params = [p for p in hcm.nets.parameters() if p.requires_grad]
    original = {"a": hcm.nets.losses_a, "b": hcm.nets.losses_b}  # what the module trains on, kind by kind
    reference: list[torch.Tensor] = []

    def losses_of(kind):
        def losses(*args):
            trained = original[kind](*args)
            again = original[kind](*args)  # the same, on a graph of its own
            reference.append(((1 - beta) * again.inverse + beta * again.forward).mean(-1).sum())
            return trained

        return losses

    checked: list[int] = []
    step = hcm.optimiser.step

    def check_then_step(*args, **kwargs):  # before the step changes the parameters
        expected = torch.autograd.grad(sum(reference[-2:]), params, allow_unused=True)  # A's + B's
        for p, want in zip(params, expected, strict=True):
            got = torch.zeros_like(p) if p.grad is None else p.grad
            torch.testing.assert_close(got, torch.zeros_like(p) if want is None else want)
        checked.append(len(params))
        return step(*args, **kwargs)

    monkeypatch.setattr(hcm.nets, "losses_a", losses_of("a"))
    monkeypatch.setattr(hcm.nets, "losses_b", losses_of("b"))
    monkeypatch.setattr(hcm.optimiser, "step", check_then_step)
    assert hcm.update(0)["trained"] == 1.0
    assert len(reference) == 2 and checked == [len(params)] and len(params) > 0


def test_training_uses_the_configured_batch_size_learning_rate_and_per_network_clip(monkeypatch) -> None:
    """Minibatches of batch_size segments per member, Adam at learning_rate, and each network's
    gradient clipped to global norm grad_clip on its own (member k of A apart from member k of B)."""
    cfg = HCMConfig(**{**SMALL, "batch_size": 12, "train_steps": 2}, learning_rate=3e-3, grad_clip=1e-3)
    hcm = HCM(cfg, 38, 4, N, "cpu", seed=0)
    hcm.observe(block(seed=3))
    shapes: list[tuple[int, ...]] = []
    batches: list[torch.Tensor] = []
    original = hcm.nets.losses_a

    def losses_a(back, fwd):
        shapes.append(tuple(back.shape))
        batches.append(back.clone())
        return original(back, fwd)

    norms: list[torch.Tensor] = []
    step = hcm.optimiser.step

    def check_then_step(*args, **kwargs):
        for params in hcm.nets.kind_parameters().values():
            squares = sum(p.grad.pow(2).flatten(1).sum(1) for p in params if p.grad is not None)
            norms.append(squares.sqrt())  # (K,) one norm per network of the kind
        return step(*args, **kwargs)

    monkeypatch.setattr(hcm.nets, "losses_a", losses_a)
    monkeypatch.setattr(hcm.optimiser, "step", check_then_step)
    hcm.update(0)
    assert shapes == [(2, 12, n, 14)] * 2  # (K, batch_size, n, D + 2), train_steps times
    assert not torch.equal(batches[0], batches[1])  # a fresh minibatch at every step
    assert all(g["lr"] == 3e-3 for g in hcm.optimiser.param_groups)
    assert len(norms) == 4 and all(((x > 0) & (x <= 1e-3 * (1 + 1e-4))).all() for x in norms)
