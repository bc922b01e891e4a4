"""Spawns: sector cells cycling 1..12, ground/air, yaw, and obstacle placement constraints (SPEC §3)."""

from __future__ import annotations

import math

import pytest
import torch

from curiofly.config import HoverConfig, L2FCConfig
from curiofly.envs.spawn import NUM_SECTORS, place_obstacles, sample_hover_starts, sample_l2fc_starts

from .conftest import place, quiet_l2fc

# SPEC §3, verbatim: cell -> (x range, y range).
CELLS = {
    1: ((-5, 0), (5, 10)), 2: ((-10, -5), (5, 10)), 3: ((-10, -5), (0, 5)), 4: ((-5, 0), (-10, -5)),
    5: ((-10, -5), (-10, -5)), 6: ((-10, -5), (-5, 0)), 7: ((0, 5), (-10, -5)), 8: ((5, 10), (-10, -5)),
    9: ((5, 10), (-5, 0)), 10: ((0, 5), (5, 10)), 11: ((5, 10), (5, 10)), 12: ((5, 10), (0, 5)),
}  # fmt: skip


def in_cell(cell: int, x: float, y: float) -> bool:
    (x0, x1), (y0, y1) = CELLS[cell]
    return x0 <= x <= x1 and y0 <= y <= y1


def check_obstacles(spawn: torch.Tensor, obstacles: torch.Tensor) -> None:
    """Every SPEC constraint, for (M, 2) spawns and (M, 3, 2) obstacles, in float64."""
    spawn, obstacles = spawn.double(), obstacles.double()
    eps = 1e-5
    fractions = torch.arange(10, 45, dtype=torch.float64) / 50  # (35,)
    for j in range(3):
        o = obstacles[:, j]
        assert ((o - spawn).norm(dim=-1) >= 1.0 - eps).all(), "obstacle within 1 m of the spawn"
        assert (o.norm(dim=-1) >= 1.0 - eps).all(), "obstacle within 1 m of the goal"
        for i in range(j):
            assert ((o - obstacles[:, i]).norm(dim=-1) >= 0.75 - eps).all(), "obstacles closer than 0.75 m"
        # o = f * p + offset with f in {10..44}/50 and the offset in [-2, 2]^2 (zero for the first one).
        offsets = o[:, None, :] - fractions[None, :, None] * spawn[:, None, :]  # (M, 35, 2)
        limit = 1e-5 if j == 0 else 2.0 + 1e-5
        assert (offsets.abs().amax(dim=-1) <= limit).any(dim=1).all(), (
            f"obstacle {j} not between spawn and goal"
        )
    # The first obstacle lies on the segment from the spawn to the goal.
    o0 = obstacles[:, 0]
    cross = spawn[:, 0] * o0[:, 1] - spawn[:, 1] * o0[:, 0]
    frac = (o0 * spawn).sum(-1) / (spawn * spawn).sum(-1)
    assert (cross.abs() < 1e-4).all() and (frac >= 0.2 - 1e-6).all() and (frac <= 0.88 + 1e-6).all()


def test_obstacle_placement_keeps_every_constraint_over_10000_draws() -> None:
    gen = torch.Generator().manual_seed(3)
    sectors = torch.arange(10_000) % NUM_SECTORS
    starts = sample_l2fc_starts(L2FCConfig(), sectors, gen)
    check_obstacles(starts.pos[:, :2], starts.obstacles)
    # The first obstacle's fraction takes every value of {10..44}/50 (spot check of the discrete draw).
    frac = (starts.obstacles[:, 0] * starts.pos[:, :2]).sum(-1) / (starts.pos[:, :2] ** 2).sum(-1)
    assert len(torch.unique(torch.round(frac * 50))) == 35


def test_obstacle_placement_over_10000_env_resets(make) -> None:
    env = make(L2FCConfig(), n=2000, seed=11)
    for _ in range(5):
        state = env.state
        check_obstacles(state.vehicle.pos[:, :2], state.obstacles)
        env.reset()


def test_spawn_positions_lie_in_their_cells_with_ground_and_air_altitudes() -> None:
    gen = torch.Generator().manual_seed(0)
    sectors = torch.arange(12_000) % NUM_SECTORS
    starts = sample_l2fc_starts(L2FCConfig(), sectors, gen)
    for s, (x, y) in zip(sectors.tolist(), starts.pos[:, :2].tolist(), strict=True):
        assert in_cell(s + 1, x, y)
    z = starts.pos[:, 2]
    ground = z == torch.tensor(0.1)
    assert 0.46 < ground.float().mean().item() < 0.54
    air = z[~ground]
    assert air.min() >= 0.1 and air.max() <= 3.0 and 1.4 < air.mean() < 1.7
    assert starts.yaw.min() >= -math.pi and starts.yaw.max() < math.pi and starts.yaw.std() > 1.7
    assert (starts.roll == 0).all() and (starts.pitch == 0).all()


def test_random_tilt_option() -> None:
    gen = torch.Generator().manual_seed(0)
    starts = sample_l2fc_starts(L2FCConfig(spawn_tilt_deg=10.0), torch.zeros(500, dtype=torch.int64), gen)
    assert starts.roll.abs().max() <= math.radians(10) and starts.roll.abs().max() > math.radians(8)
    assert starts.pitch.abs().max() <= math.radians(10) and starts.pitch.std() > 0.05


def test_impossible_obstacle_constraints_raise() -> None:
    cfg = L2FCConfig(obstacle_min_dist_goal=50.0, obstacle_max_draws=5)
    with pytest.raises(RuntimeError, match="obstacle 0"):
        place_obstacles(torch.tensor([[6.0, 6.0]]), cfg, torch.Generator().manual_seed(0))


def test_hover_spawns_within_2_m_of_the_goal() -> None:
    starts = sample_hover_starts(HoverConfig(), 5000, torch.Generator().manual_seed(0))
    d = (starts.pos - torch.tensor([0.0, 0.0, 1.5])).norm(dim=-1)
    assert d.max() <= 2.0 + 1e-5 and d.mean() > 1.2  # uniform in the ball: mean radius 1.5
    assert starts.pos[:, 2].min() >= 0.5 and (starts.obstacles == 0).all()


def test_each_copy_cycles_through_cells_1_to_12(make) -> None:
    env = make(quiet_l2fc(), n=3, seed=5)
    seen: list[list[int]] = [[], [], []]
    for _ in range(13):
        for i, (cell, (x, y)) in enumerate(
            zip(env.spawn_sector.tolist(), env.state.vehicle.pos[:, :2].tolist(), strict=True)
        ):
            assert in_cell(cell, x, y)
            seen[i].append(cell)
        env.reset()
    for i in range(3):  # staggered starts: copy i begins at cell i + 1
        assert seen[i] == [(i + k) % 12 + 1 for k in range(13)]


def test_unstaggered_copies_all_start_at_cell_1(make) -> None:
    env = make(quiet_l2fc(stagger_sectors=False), n=2)
    assert env.spawn_sector.tolist() == [1, 1]


def test_autoreset_moves_to_the_next_cell(make) -> None:
    env = make(quiet_l2fc(), n=1, seed=2)
    cells = [int(env.spawn_sector)]
    for _ in range(13):
        place(env, pos=(0.0, 0.0, 6.0))  # crash on the next step
        _, _, term, _, _ = env.step(torch.zeros(1, 4))
        assert term.item()
        cell = int(env.spawn_sector)
        x, y = env.state.vehicle.pos[0, :2].tolist()
        assert in_cell(cell, x, y)
        cells.append(cell)
    assert cells == [k % 12 + 1 for k in range(14)]


def test_fresh_start_is_at_rest_with_everything_zero(make) -> None:
    env = make(L2FCConfig(), n=4)
    s = env.state
    for t in (s.vehicle.vel, s.vehicle.omega, s.vehicle.rotor_speed, *s.motor, s.step, s.hold, s.ret):
        assert (t == 0).all()
