"""HCM's complete bonus: r_int returned ``lookahead`` steps late, so no step PPO trains on misses the
bonus of its future centres (the rollout-end hole of curiofly 0.1), and the run loop's hold-over."""

from __future__ import annotations

import torch

from curiofly.curiosity import HCM, CuriosityBlock, HCMConfig

N_SEG = 8  # n: lookahead 2n - 2 = 14
TINY = dict(
    segment_length=N_SEG,
    ensemble_size=2,
    hidden=16,
    buffer_size=4096,
    batch_size=16,
    train_steps=0,  # fixed networks: bonuses depend only on the windows
    compute_dtype="float32",
    background_training="off",
    round_decimals=None,
)


def stream(steps: int, copies: int, seed: int = 0, ends: dict[int, list[int]] | None = None):
    """A stationary stream: i.i.d. curiosity states and rewards; episode ends where ``ends`` says."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(steps, copies, 38, generator=g)
    terminated = torch.zeros(steps, copies, dtype=torch.bool)
    truncated = torch.zeros(steps, copies, dtype=torch.bool)
    for copy, at in (ends or {}).items():
        for k, step in enumerate(at):  # alternate: a crash, then a time limit, ...
            (terminated if k % 2 == 0 else truncated)[step, copy] = True
    rewards = torch.randn(steps, copies, generator=g)
    actions = torch.zeros(steps, copies, 4)
    return CuriosityBlock(obs, actions, obs, rewards, terminated, truncated)


def blocks_of(full: CuriosityBlock, sizes: list[int]) -> list[CuriosityBlock]:
    out, start = [], 0
    for size in sizes:
        out.append(CuriosityBlock(*(x[start : start + size] for x in full)))
        start += size
    return out


def trained_r_int(hcm: HCM, blocks: list[CuriosityBlock], t: int) -> list[torch.Tensor]:
    """What the run loop trains on: the last T rows of each intrinsic_reward."""
    out = []
    for block in blocks:
        out.append(hcm.intrinsic_reward(block)[-t:])
        hcm.observe(block)
    return out


def test_last_steps_of_a_rollout_get_the_interior_bonus() -> None:
    """The issue's check: on a stationary input, mean r_int over a rollout's last n steps is within 10 %
    of the interior mean; without complete_bonus it is far below (the hole)."""
    t, copies, rollouts = 64, 8, 8
    lookahead = 2 * N_SEG - 2
    full = stream(t * rollouts + lookahead, copies)
    ratios = {}
    for complete in (True, False):
        hcm = HCM(HCMConfig(**TINY, complete_bonus=complete), 38, 4, copies, "cpu", seed=0)
        sizes = [t + lookahead] + [t] * (rollouts - 1) if complete else [t] * rollouts
        r = torch.stack(trained_r_int(hcm, blocks_of(full, sizes), t)[1:])  # (R, T, N) after the first
        tail = r[:, -N_SEG:].mean()
        interior = r[:, N_SEG:-N_SEG].mean()
        ratios[complete] = float(tail / interior)
    assert abs(ratios[True] - 1.0) < 0.1, ratios
    assert ratios[False] < 0.5, ratios  # the defect this fixes: the test can tell


def test_blockwise_equals_one_pass_over_the_whole_stream() -> None:
    """Rollout by rollout with held-over steps, r_int equals one pass of a carry-free HCM over the whole
    stream (same networks), for every step whose future has been seen -- episode ends included."""
    t, copies = 40, 3
    lookahead = 2 * N_SEG - 2
    sizes = [t + lookahead, t, t, t]
    total = sum(sizes)
    ends = {0: [5, 50, 90], 1: [39, 54], 2: []}  # crash / time limit inside and at block boundaries
    full = stream(total, copies, seed=1, ends=ends)
    blockwise = HCM(HCMConfig(**TINY), 38, 4, copies, "cpu", seed=0)
    got = torch.cat(trained_r_int(blockwise, blocks_of(full, sizes), t))  # steps 0 ... 4T - 1
    one_pass = HCM(HCMConfig(**TINY, carry_over=False, complete_bonus=False), 38, 4, copies, "cpu", seed=0)
    want = one_pass.intrinsic_reward(full)[: got.shape[0]]
    assert got.shape == (4 * t, copies) and (want > 0).any()
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-7)
    one_pass.observe(full)
    assert len(blockwise.buffer) == len(one_pass.buffer)  # every centre stored exactly once


def test_no_bonus_before_the_first_block() -> None:
    hcm = HCM(HCMConfig(**TINY), 38, 4, 2, "cpu", seed=0)
    assert hcm.lookahead == 2 * N_SEG - 2
    r = hcm.intrinsic_reward(stream(50, 2))
    assert r.shape == (50, 2) and (r[: hcm.lookahead + 1] == 0).all() and (r[hcm.lookahead + 1 :] > 0).all()
