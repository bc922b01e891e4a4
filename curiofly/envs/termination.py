"""Episode end of the L2FC and Hover tasks (SPEC §3): crash rules, the success hold, and their codes."""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from curiofly.config import TaskConfig

__all__ = [
    "CRASH_ALTITUDE",
    "CRASH_GROUND",
    "CRASH_NONE",
    "CRASH_OBSTACLE",
    "CRASH_OUT_OF_BOUNDS",
    "CRASH_REASONS",
    "CRASH_TILT",
    "CrashRules",
    "crash_rules",
    "in_goal_region",
    "update_hold",
]

CRASH_NONE = 0
CRASH_ALTITUDE = 1
CRASH_OUT_OF_BOUNDS = 2
CRASH_TILT = 3
CRASH_GROUND = 4
CRASH_OBSTACLE = 5

CRASH_REASONS: dict[int, str] = {
    CRASH_NONE: "none",  # no crash
    CRASH_ALTITUDE: "altitude",  # z >= 5 m
    CRASH_OUT_OF_BOUNDS: "out_of_bounds",  # |x| >= 10 m or |y| >= 10 m
    CRASH_TILT: "tilt",  # |roll| or |pitch| > 80 deg while z <= 0.4 m
    CRASH_GROUND: "ground",  # z <= 0.2 m from the 21st step of the episode on
    CRASH_OBSTACLE: "obstacle",  # XY distance to an obstacle centre < 0.25 + 0.40 m
}
"""Crash-reason code -> name, as in ``info["episode"]["crash_reason"]``. Where several rules fire on
the same step, the code is the lowest one that fired (the order above); ``obstacle_hit`` is reported
separately and is set whenever the obstacle rule fired."""


class CrashRules(NamedTuple):
    """Which crash rule fires for each copy; each field (N,) bool, in code order 1..5."""

    altitude: Tensor
    out_of_bounds: Tensor
    tilt: Tensor
    ground: Tensor
    obstacle: Tensor

    def fired(self) -> Tensor:
        """(N,) bool: some rule fired."""
        return self.altitude | self.out_of_bounds | self.tilt | self.ground | self.obstacle

    def reason(self) -> Tensor:
        """(N,) int64 code: the lowest rule that fired (1..5), or 0."""
        code = torch.zeros(self.altitude.shape, dtype=torch.int64, device=self.altitude.device)
        for value in range(len(self), 0, -1):  # lowest code last, so it wins
            code = torch.where(self[value - 1], value, code)
        return code


def crash_rules(
    pos: Tensor,
    roll: Tensor,
    pitch: Tensor,
    episode_step: Tensor,
    obstacle_dist: Tensor,
    cfg: TaskConfig,
    hit_distance: float,
) -> CrashRules:
    """Evaluate every crash rule at the state after a step.

    Args:
        pos: (N, 3) world position after the step.
        roll, pitch: (N,) attitude in rad.
        episode_step: (N,) number of environment steps of the episode including this one (1-based).
        obstacle_dist: (N, M) XY distances to the M present obstacles (M may be 0).
        cfg: the task's limits.
        hit_distance: obstacle radius + vehicle collision radius, m.
    """
    x, y, z = pos[:, 0], pos[:, 1], pos[:, 2]
    altitude = z >= cfg.max_altitude
    bounds = (x.abs() >= cfg.arena_half_width) | (y.abs() >= cfg.arena_half_width)
    max_tilt = math.radians(cfg.max_tilt_deg)
    tilt = ((roll.abs() > max_tilt) | (pitch.abs() > max_tilt)) & (z <= cfg.tilt_check_altitude)
    ground = (z <= cfg.ground_altitude) & (episode_step > cfg.grace_steps)
    obstacle = torch.zeros_like(altitude)
    for j in range(obstacle_dist.shape[-1]):
        obstacle = obstacle | (obstacle_dist[:, j] < hit_distance)
    return CrashRules(altitude, bounds, tilt, ground, obstacle)


def in_goal_region(pos: Tensor, yaw_err: Tensor, cfg: TaskConfig) -> Tensor:
    """(N,) bool: inside the success region, |x|, |y| < 0.5, |z - 1.5| < 0.25 m and |e_psi| < 0.1 rad.

    Uses |e_psi|, or the signed e_psi as the authors did with ``cfg.success_yaw_signed``.
    """
    goal = cfg.goal
    yaw = yaw_err if cfg.success_yaw_signed else yaw_err.abs()
    return (
        ((pos[:, 0] - goal[0]).abs() < cfg.success_half_width_xy)
        & ((pos[:, 1] - goal[1]).abs() < cfg.success_half_width_xy)
        & ((pos[:, 2] - goal[2]).abs() < cfg.success_half_height)
        & (yaw < cfg.success_max_yaw_error)
    )


def update_hold(hold: Tensor, inside: Tensor, consecutive: bool) -> Tensor:
    """Advance the success-hold counter (N,) int64 by one step.

    Counts steps inside the region within the episode; with ``consecutive``, leaving restarts it at 0.
    (The authors' counter never restarted, not even across episodes: ``hold_across_episodes`` makes the
    env carry it over a reset.)
    """
    inc = inside.to(hold.dtype)
    if consecutive:
        return (hold + inc) * inc
    return hold + inc
