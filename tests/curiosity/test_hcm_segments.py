"""Segments, masks, waypoints, Γ and the κ-spread, against hand-computed values."""

from __future__ import annotations

import pytest
import torch

from curiofly.curiosity.segments import (
    covered_steps,
    curiosity_states,
    gather_windows,
    spread,
    spread_kernel,
    valid_centres,
    waypoints,
)


def test_waypoints_of_a_hand_made_segment() -> None:
    n = 4  # waypoint rows 0, n/2 = 2, n - 1 = 3
    back = torch.zeros(n, 12)
    fwd = torch.zeros(n, 12)
    back[:, :3] = torch.tensor([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.2, 0.1, 1.1], [0.3, 0.2, 1.2]])
    fwd[:, :3] = torch.tensor([[0.4, 0.3, 1.3], [0.6, 0.3, 1.4], [0.8, 0.5, 1.5], [1.0, 0.7, 1.5]])
    fwd[:, 3:] = 7.0  # the rotation matrix plays no part
    expected = torch.tensor([-0.4, -0.3, -0.3, -0.6, -0.4, -0.4, -0.7, -0.5, -0.3])
    torch.testing.assert_close(waypoints(back, fwd), expected)
    torch.testing.assert_close(waypoints(back.expand(5, 2, n, 12), fwd.expand(5, 2, n, 12))[3, 1], expected)


def test_spread_kernel_hand_values() -> None:
    torch.testing.assert_close(spread_kernel(3, 0.5), torch.tensor([0.25, 0.5, 1.0, 0.5, 0.25]) / 3)
    torch.testing.assert_close(
        spread_kernel(3, 0.5, divide_by_n=False), torch.tensor([0.25, 0.5, 1.0, 0.5, 0.25])
    )
    kernel = spread_kernel(100, 0.9)
    assert kernel.numel() == 199
    assert kernel[99] == pytest.approx(0.01)  # the centre, once: κ⁰ / n
    assert kernel[0] == pytest.approx(0.9**99 / 100) and kernel[198] == kernel[0]


def test_spread_adds_kappa_powers_around_each_bonus_and_drops_the_edges() -> None:
    n, kappa = 3, 0.5
    bonus = torch.zeros(8, 2)
    bonus[1, 0] = 6.0  # near the start: the offsets -2 ... -1 fall off the sequence edge at -1
    bonus[5, 1] = 3.0
    out = spread(bonus, spread_kernel(n, kappa))
    expected0 = torch.tensor([1.0, 2.0, 1.0, 0.5, 0, 0, 0, 0])  # 6 x κ^|t-1| / 3
    expected1 = torch.tensor([0, 0, 0, 0.25, 0.5, 1.0, 0.5, 0.25])  # 3 x κ^|t-5| / 3
    torch.testing.assert_close(out[:, 0], expected0)
    torch.testing.assert_close(out[:, 1], expected1)
    both = bonus.clone()
    both[4, 0] = 3.0  # overlapping spreads add up
    torch.testing.assert_close(spread(both, spread_kernel(n, kappa))[:, 0], expected0 + expected1.roll(-1))


def test_segments_do_not_cross_an_episode_boundary() -> None:
    s, n = 14, 3  # window starts c = 0 ... 8, each window covers rows c ... c + 5
    present = torch.ones(s, 2, dtype=torch.bool)
    ends = torch.zeros(s, 2, dtype=torch.bool)
    ends[6, 0] = True  # copy 0: an episode ends at step 6, step 7 starts the next one
    valid = valid_centres(present, ends, n, cross_episodes=False)
    assert valid.shape == (9, 2)
    # Invalid: windows with the end on rows c ... c + 4 (c = 2 ... 6). Valid: c = 1 (the end on its
    # last row, all its states in the first episode) and c = 7, 8 (wholly in the second episode).
    assert valid[:, 0].tolist() == [True, True, False, False, False, False, False, True, True]
    assert valid[:, 1].all()  # copy 1 has no boundary
    assert valid_centres(present, ends, n, cross_episodes=True).all()  # the authors' code


def test_absent_steps_invalidate_windows() -> None:
    s, n = 10, 2
    present = torch.ones(s, 1, dtype=torch.bool)
    present[:3] = False  # an empty carry before the first rollout
    valid = valid_centres(present, torch.zeros(s, 1, dtype=torch.bool), n, cross_episodes=True)
    assert valid[:, 0].tolist() == [False, False, False, True, True, True, True]
    assert valid_centres(present[:3], present[:3], n, False).shape == (0, 1)  # shorter than 2n


def test_covered_steps_are_the_union_of_valid_windows() -> None:
    n = 2
    valid = torch.tensor([[True], [False], [False], [False], [True], [False]])  # S = 6 + 3 = 9
    covered = covered_steps(valid, n)
    assert covered[:, 0].tolist() == [True, True, True, True, True, True, True, True, False]
    valid = torch.tensor([[True], [False], [False], [False], [False], [True]])  # S = 9: rows 0-3, 5-8
    assert covered_steps(valid, n)[:, 0].tolist() == [True, True, True, True, False, True, True, True, True]


def test_curiosity_states_pick_position_and_rotation_and_round() -> None:
    obs = torch.arange(38, dtype=torch.float32).expand(2, 3, 38) + 0.123456
    states = curiosity_states(obs, (0, 1, 2, 9, 10, 11, 12, 13, 14, 15, 16, 17), round_decimals=2)
    assert states.shape == (2, 3, 12) and states.dtype == torch.float32
    torch.testing.assert_close(states[0, 0, :4], torch.tensor([0.12, 1.12, 2.12, 9.12]))
    raw = curiosity_states(obs, (0, 9), round_decimals=None)
    torch.testing.assert_close(raw[1, 2], torch.tensor([0.123456, 9.123456]))


def test_gather_windows() -> None:
    n, d = 2, 12
    seq = torch.arange(2 * 7 * (d + 2), dtype=torch.float32).view(2, 7, d + 2)  # (N, S, D + 2)
    windows = gather_windows(seq, torch.tensor([1, 0]), torch.tensor([3, 0]), 2 * n)
    assert windows.shape == (2, 2 * n, d + 2) and windows.is_contiguous()
    torch.testing.assert_close(windows[0], seq[1, 3:7])
    torch.testing.assert_close(windows[1], seq[0, 0:4])
