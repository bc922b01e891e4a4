"""The 38-entry observation of the L2FC and Hover tasks, and the yaw target it is built around (SPEC §3).

| index | content |
|---|---|
| 0-2 | position x, y, z (world), rounded to ``obs_position_resolution`` (0.01 m) |
| 3-5 | linear velocity in the body frame |
| 6-8 | change of 3-5 since the previous environment step (not divided by dt) |
| 9-17 | rotation matrix, row-major, of (roll, pitch, yaw error): the yaw replaced by the yaw error |
| 18-20 | angular velocity (body frame) |
| 21-23 | change of 18-20 since the previous environment step |
| 24-27 | previous motor command u in [0, 1] |
| 28-36 | per obstacle j: (ox_j - x, oy_j - y, XY distance); zeros for absent obstacles |
| 37 | 3-D distance to the goal [choice: 3-D, as the authors' code]; XY with ``goal_distance_obs='xy'`` |
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = [
    "ACT_DIM",
    "MAX_OBSTACLES",
    "OBS_DIM",
    "OBS_INDEX",
    "OBS_NAMES",
    "build_observation",
    "desired_heading",
    "obstacle_features",
    "relative_attitude",
]

OBS_DIM = 38
"""Length of the observation vector."""
ACT_DIM = 4
"""One action per motor."""
MAX_OBSTACLES = 3
"""Obstacle slots in the observation."""

OBS_INDEX: dict[str, slice] = {
    "position": slice(0, 3),
    "lin_vel_body": slice(3, 6),
    "lin_vel_change": slice(6, 9),
    "rotation": slice(9, 18),
    "ang_vel_body": slice(18, 21),
    "ang_vel_change": slice(21, 24),
    "prev_command": slice(24, 28),
    "obstacles": slice(28, 37),
    "goal_distance": slice(37, 38),
}
"""Named blocks of the observation, in order."""

OBS_NAMES: tuple[str, ...] = (
    ("x", "y", "z", "vx_body", "vy_body", "vz_body", "dvx_body", "dvy_body", "dvz_body")
    + tuple(f"rot_{r}{c}" for r in range(3) for c in range(3))
    + ("wx", "wy", "wz", "dwx", "dwy", "dwz", "u0", "u1", "u2", "u3")
    + tuple(f"obstacle{j}_{k}" for j in range(MAX_OBSTACLES) for k in ("dx", "dy", "dist"))
    + ("goal_distance",)
)
"""Name of every observation entry, index by index."""


def desired_heading(
    pos: Tensor, goal: Tensor, last: Tensor, freeze_half_width: float, formula: str = "atan2"
) -> Tensor:
    """Unit vector (cos psi_d, sin psi_d), (N, 2), of the yaw psi_d = atan2(g_y - y, g_x - x) that points
    from the vehicle towards the goal in the XY plane.

    Within ``freeze_half_width`` of the goal in both x and y the bearing is ill-conditioned, so the last
    target is kept (SPEC §3; atan2 fixes the authors' bearing formula, which was right only for x < 0).
    Carried as a unit vector rather than an angle, the step needs no trigonometry for it.

    Args:
        pos: (N, 3) world position.
        goal: (3,) goal position.
        last: (N, 2) target of the previous step.
        freeze_half_width: half-width of the square around the goal where the target is frozen, m.
        formula: 'atan2', or 'authors': psi_d = arctan((g_y - y) / (g_x - x)) in [-pi/2, pi/2], the
            bearing where g_x - x > 0 and its opposite where g_x - x < 0 (``TaskConfig.yaw_target``).
    """
    dx = goal[0] - pos[:, 0]  # (N,)
    dy = goal[1] - pos[:, 1]
    frozen = (dx.abs() < freeze_half_width) & (dy.abs() < freeze_half_width)
    inv = torch.rsqrt((dx * dx + dy * dy).clamp(min=1e-24))
    if formula == "authors":  # arctan(dy / dx) has cos >= 0: the bearing's direction flips with dx < 0
        inv = torch.where(dx < 0, -inv, inv)
    bearing = torch.stack((dx * inv, dy * inv), dim=-1)
    return torch.where(frozen[:, None], last, bearing)


def relative_attitude(
    rot: Tensor, heading: Tensor, wrap: bool = True
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Attitude with the yaw replaced by the yaw error e_psi = wrap(psi - psi_d).

    Z-Y-X Euler angles give R = Rz(psi) Ry(theta) Rx(phi), so Rz(-psi_d) R is the rotation matrix of
    (phi, theta, e_psi): rotations about z commute. Roll, pitch and e_psi are read off it.

    Args:
        rot: (N, 3, 3) body-to-world rotation matrix.
        heading: (N, 2) (cos psi_d, sin psi_d).
        wrap: False gives the authors' unwrapped error psi - psi_d, with psi in (-pi, pi] read off
            ``rot`` and psi_d = atan2 of ``heading`` (rot_rel, roll and pitch are unchanged).

    Returns:
        rot_rel (N, 3, 3), roll (N,), pitch (N,), yaw error (N,) in (-pi, pi] (with ``wrap``).
    """
    c, s = heading[:, 0:1], heading[:, 1:2]  # (N, 1)
    row0 = c * rot[:, 0] + s * rot[:, 1]  # (N, 3)
    row1 = c * rot[:, 1] - s * rot[:, 0]
    row2 = rot[:, 2]
    rot_rel = torch.stack((row0, row1, row2), dim=1)
    roll = torch.atan2(row2[:, 1], row2[:, 2])
    pitch = torch.asin((-row2[:, 0]).clamp(-1.0, 1.0))
    if not wrap:
        psi = torch.atan2(rot[:, 1, 0], rot[:, 0, 0])
        psi = torch.where(psi <= -math.pi, psi + 2.0 * math.pi, psi)  # (-pi, pi]
        return rot_rel, roll, pitch, psi - torch.atan2(heading[:, 1], heading[:, 0])
    err = torch.atan2(row1[:, 0], row0[:, 0])
    err = torch.where(err <= -math.pi, err + 2.0 * math.pi, err)  # (-pi, pi], as wrap_angle
    return rot_rel, roll, pitch, err


def obstacle_features(pos: Tensor, obstacles: Tensor, num_obstacles: int) -> tuple[Tensor, Tensor]:
    """Relative obstacle positions and XY distances.

    Args:
        pos: (N, 3) vehicle position.
        obstacles: (N, MAX_OBSTACLES, 2) obstacle centres (x, y); slots past ``num_obstacles`` are ignored.
        num_obstacles: obstacles present, 0..3 (static).

    Returns:
        features (N, 3 * MAX_OBSTACLES): (dx, dy, dist) per slot, zero for absent obstacles;
        dist (N, num_obstacles): XY distances to the present obstacles.
    """
    n = pos.shape[0]
    rel = obstacles[:, :num_obstacles] - pos[:, None, :2]  # (N, M, 2)
    dist = rel.norm(dim=-1)  # (N, M)
    feats = torch.cat((rel, dist.unsqueeze(-1)), dim=-1)  # (N, M, 3)
    pad = feats.new_zeros(n, MAX_OBSTACLES - num_obstacles, 3)
    return torch.cat((feats, pad), dim=1).reshape(n, 3 * MAX_OBSTACLES), dist


def build_observation(
    pos: Tensor,
    vel_body: Tensor,
    prev_vel_body: Tensor,
    rot_rel: Tensor,
    omega: Tensor,
    prev_omega: Tensor,
    command: Tensor,
    obstacle_feats: Tensor,
    goal: Tensor,
    resolution: float,
    goal_distance: str = "3d",
) -> Tensor:
    """Assemble the (N, 38) observation in SPEC order (see the module docstring).

    Args:
        pos: (N, 3) world position (rounded here to ``resolution``; 0 keeps it exact).
        vel_body: (N, 3) body-frame linear velocity now; ``prev_vel_body`` (N, 3) one step before.
        rot_rel: (N, 3, 3) rotation matrix of (roll, pitch, yaw error), from `relative_attitude`.
        omega: (N, 3) body angular velocity now; ``prev_omega`` (N, 3) one step before.
        command: (N, 4) previous motor command u in [0, 1].
        obstacle_feats: (N, 9) from `obstacle_features`.
        goal: (3,) goal position.
        resolution: rounding step of the observed position, m.
        goal_distance: entry 37, '3d' or 'xy' (``TaskConfig.goal_distance_obs``).
    """
    n = pos.shape[0]
    shown = torch.round(pos / resolution) * resolution if resolution > 0 else pos
    if goal_distance == "xy":
        goal_dist = (pos[:, :2] - goal[:2]).norm(dim=-1, keepdim=True)  # (N, 1), XY
    else:
        goal_dist = (pos - goal).norm(dim=-1, keepdim=True)  # (N, 1), 3-D
    parts = (
        shown,
        vel_body,
        vel_body - prev_vel_body,
        rot_rel.reshape(n, 9),  # row-major
        omega,
        omega - prev_omega,
        command,
        obstacle_feats,
        goal_dist,
    )
    return torch.cat(parts, dim=-1)  # (N, 38)
