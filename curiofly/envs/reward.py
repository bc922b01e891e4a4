"""The reward terms of the L2FC and Hover tasks (SPEC §3) and this project's two optional shaping terms
(r_prog, r_near: 0 unless a preset turns them on; r_near sums the proximity costs of the obstacles and
of the arena's walls), as pure functions of the state.

r_ext = r_pos + r_att + r_yaw + r_vel + r_obs, replaced as a whole by the crash (-10) or success (+500)
reward on a terminal step (the paper's equation; the authors' code still added three of the terms, taken
at the next start: ``TaskConfig.terminal_reward='authors'``, assembled in `curiofly.envs.core`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from curiofly.config import TaskConfig

__all__ = ["REWARD_TERMS", "RewardTerms", "course_closeness", "position_score", "reward_terms"]

REWARD_TERMS = ("r_pos", "r_att", "r_yaw", "r_vel", "r_obs", "r_prog", "r_near")
"""Names of the reward terms, as in ``info["reward_terms"]``."""


class RewardTerms(NamedTuple):
    """The reward terms of one step, each (N,)."""

    r_pos: Tensor  # mean of the three per-axis position scores
    r_att: Tensor  # -(|roll| + |pitch| + |e_psi|) / 25, angles in degrees
    r_yaw: Tensor  # -|e_psi| (rad)
    r_vel: Tensor  # +0.3 ||v|| + 0.06 ||omega||
    r_obs: Tensor  # 0.01 D / mean(D); zero without obstacles
    r_prog: Tensor  # shaping: speed towards the goal less overspeed, command on the ground (0 by default)
    r_near: Tensor  # shaping: -weights * proximities to obstacles and walls, collision courses (0 by default)

    def total(self) -> Tensor:
        """Sum of the terms, (N,)."""
        return self.r_pos + self.r_att + self.r_yaw + self.r_vel + self.r_obs + self.r_prog + self.r_near


def position_score(error: Tensor, scale: float, norm: float, limit: float, outside: float) -> Tensor:
    """Per-axis score ``scale (1 - error / norm)``, or ``outside`` where ``error > limit``.

    Args:
        error: (N,) absolute position error on one axis, m.
    """
    return torch.where(error > limit, torch.full_like(error, outside), scale * (1.0 - error / norm))


def _goal_distance_xy(pos: Tensor, goal: tuple[float, float, float]) -> Tensor:
    """(N,) XY distance of positions (N, 3) to the goal, m (the yaw cost's and r_near's goal fades)."""
    return (pos[:, :2] - pos.new_tensor(goal[:2])).norm(dim=-1)


def course_closeness(
    offset: Tensor, vel_xy: Tensor, hit_distance: float, margin: float, horizon: float
) -> Tensor:
    """How close to a hit the straight course ahead runs, per obstacle, in [0, 1].

    ``max(0, 1 - m / margin) * (1 - t / horizon)`` where the vehicle closes in on the obstacle and reaches
    its closest approach within ``horizon`` (0 < t < horizon), else 0: t is the time to the closest
    approach at the present XY velocity, m the clearance there (distance minus ``hit_distance``).

    Args:
        offset: (N, M, 2) obstacle centres minus the vehicle's XY position, m.
        vel_xy: (N, 1, 2) or (N, M, 2) XY velocity, m/s.
    """
    speed2 = (vel_xy * vel_xy).sum(-1).clamp(min=1e-6)
    t = (offset * vel_xy).sum(-1) / speed2  # (N, M) s; <= 0: moving away (or at rest)
    miss = (offset - vel_xy * t.unsqueeze(-1)).norm(dim=-1) - hit_distance
    near = (1.0 - miss / margin).clamp(0.0, 1.0)
    soon = (1.0 - t / horizon).clamp(max=1.0) * (t > 0)
    return near * soon.clamp(min=0.0)


def reward_terms(
    pos: Tensor,
    roll: Tensor,
    pitch: Tensor,
    yaw_err: Tensor,
    vel: Tensor,
    omega: Tensor,
    obstacle_dist_sum: Tensor,
    obstacle_dist_mean: Tensor,
    cfg: TaskConfig,
    obstacle_dist: Tensor | None = None,
    hit_distance: float = 0.0,
    command: Tensor | None = None,
    obstacle_xy: Tensor | None = None,
) -> RewardTerms:
    """Evaluate the reward terms at one state.

    Args:
        pos: (N, 3) world position.
        roll, pitch, yaw_err: (N,) attitude in rad, with the yaw error (wrapped) in place of the yaw.
        vel: (N, 3) world-frame linear velocity (r_vel takes its norm, r_prog its components).
        omega: (N, 3) angular velocity.
        obstacle_dist_sum: (N,) D, the sum of the XY distances to the obstacles.
        obstacle_dist_mean: (N,) running mean of D over the episode so far, floored (ignored without
            obstacles).
        cfg: the task's constants.
        obstacle_dist: (N, M) XY distances to the obstacles' centres (for r_near; None: r_near = 0).
        hit_distance: obstacle radius + vehicle collision radius, m (for r_near).
        command: (N, 4) the motor commands u in [0, 1] (for r_prog's take-off part; None: that part is 0).
        obstacle_xy: (N, M, 2) the obstacles' centres (for r_near's course part; None: that part is 0).
    """
    goal = cfg.goal
    err_x = (pos[:, 0] - goal[0]).abs()
    err_y = (pos[:, 1] - goal[1]).abs()
    err_z = (pos[:, 2] - goal[2]).abs()
    scale, outside = cfg.reward_pos_scale, cfg.reward_pos_outside
    p_x = position_score(err_x, scale, cfg.reward_pos_norm_xy, cfg.reward_pos_limit_xy, outside)
    p_y = position_score(err_y, scale, cfg.reward_pos_norm_xy, cfg.reward_pos_limit_xy, outside)
    p_z = position_score(err_z, scale, cfg.reward_pos_norm_z, cfg.reward_pos_limit_z, outside)
    r_pos = (p_x + p_y + p_z) / 3.0

    abs_yaw = yaw_err.abs()
    if cfg.reward_yaw_radius is not None:  # the yaw cost fades from R to 2 R away from the goal
        goal_dist = _goal_distance_xy(pos, goal)
        abs_yaw = abs_yaw * (2.0 - goal_dist / cfg.reward_yaw_radius).clamp(0.0, 1.0)
    to_deg = 180.0 / math.pi
    r_att = -(roll.abs() + pitch.abs() + abs_yaw) * to_deg / cfg.reward_att_deg_divisor
    r_yaw = -cfg.reward_yaw_weight * abs_yaw
    r_vel = cfg.reward_lin_vel_weight * vel.norm(dim=-1) + cfg.reward_ang_vel_weight * omega.norm(dim=-1)
    obstacles = cfg.obstacle_spec
    if obstacles is not None:
        r_obs = obstacles.reward_weight * obstacle_dist_sum / obstacle_dist_mean
    else:
        r_obs = torch.zeros_like(r_pos)
    r_prog = torch.zeros_like(r_pos)
    w_xy, w_z = cfg.reward_progress_xy_weight, cfg.reward_progress_z_weight
    w_across = cfg.reward_across_speed_weight
    if w_xy != 0.0 or w_across != 0.0:  # settled when the step is built: no cost when off
        to_goal = pos.new_tensor(goal[:2]) - pos[:, :2]
        unit = to_goal / to_goal.norm(dim=-1, keepdim=True).clamp(min=1e-3)
        towards = (vel[:, :2] * unit).sum(-1)  # (N,) m/s
        r_prog = r_prog + w_xy * towards
        if w_across != 0.0:
            r_prog = r_prog - w_across * (vel[:, :2] - towards.unsqueeze(-1) * unit).norm(dim=-1)
    if w_z != 0.0:
        r_prog = r_prog + w_z * vel[:, 2] * torch.sign(goal[2] - pos[:, 2])
    if cfg.reward_overspeed_weight != 0.0:
        overspeed = (vel[:, :2].norm(dim=-1) - cfg.reward_speed_limit).clamp(min=0.0)
        r_prog = r_prog - cfg.reward_overspeed_weight * overspeed
    w_takeoff = cfg.reward_takeoff_weight
    if w_takeoff != 0.0 and command is not None:
        on_ground = (pos[:, 2] <= cfg.ground_altitude).to(r_prog.dtype)
        throttle = command.amin(-1) if cfg.reward_takeoff_form == "min" else command.mean(-1)
        r_prog = r_prog + w_takeoff * throttle * on_ground
    r_near = torch.zeros_like(r_pos)
    if obstacles is not None and obstacles.near_weight != 0.0 and obstacle_dist is not None:
        closeness = (1.0 - (obstacle_dist - hit_distance) / obstacles.near_margin).clamp(min=0.0)
        r_near = -obstacles.near_weight * closeness.sum(-1)
    if obstacles is not None and obstacles.course_weight != 0.0 and obstacle_xy is not None:
        r_near = r_near - obstacles.course_weight * course_closeness(
            obstacle_xy - pos[:, None, :2], vel[:, None, :2], hit_distance, obstacles.near_margin,
            obstacles.course_horizon,
        ).sum(-1)  # fmt: skip
    if obstacles is not None and obstacles.near_goal_radius is not None:  # obstacle parts fade at the goal
        goal_dist = _goal_distance_xy(pos, goal)
        r_near = r_near * (goal_dist / obstacles.near_goal_radius).clamp(max=1.0)
    if cfg.reward_wall_weight != 0.0:
        clearance = cfg.arena_half_width - pos[:, :2].abs()  # (N, 2) m to the wall on x and y
        closeness = (1.0 - clearance / cfg.reward_wall_margin).clamp(min=0.0)
        r_near = r_near - cfg.reward_wall_weight * closeness.sum(-1)
    return RewardTerms(r_pos, r_att, r_yaw, r_vel, r_obs, r_prog, r_near)
