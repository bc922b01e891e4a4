"""The pure step of the batched task env: motor layer, physics, obstacles, reward, termination, observation
and the branch-free reset, as ONE function of tensors (so torch.compile can fuse all of it).

Random numbers come in as arguments (the motor noise draws and a pool of pre-drawn episode starts), since a
``torch.Generator`` does not trace. Finished copies are replaced by a fresh start with ``torch.where``
(gymnax's pattern), never by indexing, so the step has no data-dependent control flow.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import torch
from torch import Tensor

from curiofly.config import SimConfig, TaskConfig, VehicleConfig
from curiofly.dynamics.integrators import build_control_step
from curiofly.dynamics.rotations import quat_from_euler, quat_to_rotmat
from curiofly.dynamics.rotors import RotorGeometry
from curiofly.dynamics.state import VehicleState
from curiofly.envs.motor_layer import MotorLayerState, motor_layer_step
from curiofly.envs.observation import (
    OBS_DIM,
    build_observation,
    desired_heading,
    obstacle_features,
    relative_attitude,
)
from curiofly.envs.reward import RewardTerms, reward_terms
from curiofly.envs.spawn import Starts
from curiofly.envs.termination import crash_rules, in_goal_region, update_hold

__all__ = [
    "FRESH_DIM",
    "NUM_METRICS",
    "EpisodeStats",
    "StepOutput",
    "TaskState",
    "build_step_core",
    "dense_state",
    "fresh_rows",
    "grounded_rows",
    "unpack_fresh",
]

NUM_METRICS = 8
"""Per-step metrics summed over an episode: |x|, |y|, |z| errors, |roll|, |pitch|, |e_psi|, 3-D goal
distance, mean XY distance to the obstacles."""


class TaskState(NamedTuple):
    """Everything the task env carries from one step to the next, for N copies."""

    vehicle: VehicleState  # rigid body + rotor speeds
    motor: MotorLayerState  # command-layer filter, OU noise, last command u
    heading: Tensor  # (N, 2) (cos, sin) of the desired yaw psi_d of the last step
    vel_body: Tensor  # (N, 3) body-frame linear velocity at the last step (obs 3-5)
    obstacles: Tensor  # (N, 3, 2) obstacle centres (x, y), m
    step: Tensor  # (N,) int64 environment steps taken in the episode
    hold: Tensor  # (N,) int64 steps counted inside the success region
    obstacle_dist_sum: Tensor  # (N,) sum of D over the episode's steps (for r_obs's running mean)
    obstacle_leak: Tensor  # (N, 3) the authors' leaky accumulator: D_t, sum of D_1..D_t, t; never reset
    ret: Tensor  # (N,) episode return so far
    metric_sums: Tensor  # (N, NUM_METRICS) per-step metrics summed over the episode
    resets: Tensor  # (N,) int64 episode starts consumed by this copy (its spawn-cycle position)


class EpisodeStats(NamedTuple):
    """Per-episode statistics of every copy, each (N,); meaningful where the episode ended this step."""

    done: Tensor  # bool: terminated | truncated
    ret: Tensor  # return (sum of rewards over agent steps)
    length: Tensor  # int64 agent steps (calls of step)
    crashed: Tensor  # bool: any crash rule fired (obstacle hits included)
    crash_reason: Tensor  # int64 code of termination.CRASH_REASONS
    obstacle_hit: Tensor  # bool: the obstacle rule fired
    success: Tensor  # bool
    means: Tensor  # (N, NUM_METRICS) episode means of the metrics


class StepOutput(NamedTuple):
    """What one call of the step core returns."""

    state: TaskState  # after the automatic reset
    obs: Tensor  # (N, 38) after the reset (a fresh start's observation where done)
    reward: Tensor  # (N,) summed over the action's sub-steps
    terminated: Tensor  # (N,) bool
    truncated: Tensor  # (N,) bool, time limit (never together with terminated)
    final_obs: Tensor  # (N, 38) before the reset
    terms: RewardTerms  # each (N,), summed over sub-steps, unreplaced by terminal values
    episode: EpisodeStats  # of the episode that ended (where done)
    visit_index: Tensor  # (R, N) int64 flat visitation cell of each sub-step
    visit_weight: Tensor  # (R, N) int64 1 where that sub-step counts (alive, inside the grid)
    actions_finite: Tensor  # () bool: every action entry was finite


def _select(mask: Tensor, a: Tensor, b: Tensor) -> Tensor:
    """torch.where with a (N,) mask broadcast over the trailing dims of a and b."""
    return torch.where(mask.view(-1, *([1] * (a.dim() - 1))), a, b)


def select_state(mask: Tensor, a: TaskState, b: TaskState) -> TaskState:
    """Per copy: ``a`` where ``mask`` (N,) else ``b``."""
    vehicle = VehicleState(*(_select(mask, x, y) for x, y in zip(a.vehicle, b.vehicle, strict=True)))
    motor = MotorLayerState(*(_select(mask, x, y) for x, y in zip(a.motor, b.motor, strict=True)))
    rest = (_select(mask, x, y) for x, y in zip(a[2:], b[2:], strict=True))
    return TaskState(vehicle, motor, *rest)


def dense_state(state: TaskState) -> TaskState:
    """A dense, unaliased copy of every tensor of ``state``, as the compiled step returns them (its guards
    check strides and aliasing: a state that looks different would trigger a recompile)."""

    def copy(t: Tensor) -> Tensor:
        return t.clone(memory_format=torch.contiguous_format)

    vehicle = VehicleState(*(copy(t) for t in state.vehicle))
    motor = MotorLayerState(*(copy(t) for t in state.motor))
    return TaskState(vehicle, motor, *(copy(t) for t in state[2:]))


def _to_body(rot: Tensor, vec: Tensor) -> Tensor:
    """World-frame (N, 3) vectors into the body frame with the body-to-world ``rot`` (N, 3, 3): R^T v."""
    return (rot * vec.unsqueeze(-1)).sum(-2)


# A fresh start, as pre-drawn by the env: [pos 3 | quat 4 | heading 2 | obstacles 6 | observation 38].
_FRESH_SPLITS = (3, 4, 2, 6, OBS_DIM)
FRESH_DIM = sum(_FRESH_SPLITS)
"""Numbers per pre-computed fresh start (see `fresh_rows`)."""


def fresh_rows(starts: Starts, cfg: TaskConfig) -> Tensor:
    """Pre-compute M episode starts for the step core: (M, FRESH_DIM).

    The start is at rest with rotors, command layer and OU noise at zero (SPEC §3); its observation
    (with zero velocity changes) is computed here, outside the compiled step, since it depends only on
    the start. At a start there is no earlier yaw target to keep, so the bearing is used even near the goal.
    """
    m = starts.pos.shape[0]
    goal = starts.pos.new_tensor(cfg.goal)
    quat = quat_from_euler(starts.roll, starts.pitch, starts.yaw)  # (M, 4)
    never_frozen = 0.0
    heading = desired_heading(starts.pos, goal, starts.pos.new_zeros(m, 2), never_frozen, cfg.yaw_target)
    rot_rel, _, _, _ = relative_attitude(quat_to_rotmat(quat), heading)
    feats, _ = obstacle_features(starts.pos, starts.obstacles, cfg.num_obstacles)
    zeros3, zeros4 = starts.pos.new_zeros(m, 3), starts.pos.new_zeros(m, 4)
    obs = build_observation(
        starts.pos, zeros3, zeros3, rot_rel, zeros3, zeros3, zeros4, feats, goal, cfg.obs_position_resolution,
        cfg.goal_distance_obs,
    )  # fmt: skip
    return torch.cat((starts.pos, quat, heading, starts.obstacles.reshape(m, 6), obs), dim=-1)


def grounded_rows(rows: Tensor, cfg: TaskConfig, ground_z: float) -> Tensor:
    """The starts of ``rows`` (M, FRESH_DIM) moved onto the ground at ``ground_z``, level, with yaw 0: the
    start of the authors' "horizon" reset. XY and obstacles are kept; heading and observation recomputed."""
    m = rows.shape[0]
    pos, _, _, obstacles, _ = torch.split(rows, list(_FRESH_SPLITS), dim=-1)
    ground = torch.cat((pos[:, :2], torch.full_like(pos[:, 2:], ground_z)), dim=-1)
    zero = rows.new_zeros(m)
    return fresh_rows(Starts(ground, zero, zero, zero, obstacles.reshape(m, 3, 2)), cfg)


def unpack_fresh(rows: Tensor, resets: Tensor) -> tuple[TaskState, Tensor]:
    """(N, FRESH_DIM) rows and the copies' start counts (N,) -> (fresh TaskState, its observation (N, 38))."""
    n = rows.shape[0]
    pos, quat, heading, obstacles, obs = torch.split(rows, list(_FRESH_SPLITS), dim=-1)
    zeros3 = rows.new_zeros(n, 3)
    zeros4 = rows.new_zeros(n, 4)
    izeros = torch.zeros_like(resets)
    fzeros = rows.new_zeros(n)
    state = TaskState(
        VehicleState(pos, quat, zeros3, zeros3, zeros4),
        MotorLayerState(zeros4, zeros4, zeros4),
        heading, zeros3, obstacles.reshape(n, 3, 2), izeros, izeros, fzeros, zeros3, fzeros,
        rows.new_zeros(n, NUM_METRICS), resets,
    )  # fmt: skip
    return state, obs


def _truncate(x: Tensor, resolution: float) -> Tensor:
    """``x`` truncated towards zero to multiples of ``resolution`` (0: unchanged), as int(100 x) / 100."""
    return torch.trunc(x / resolution) * resolution if resolution > 0 else x


def _leaky_obstacle_mean(leak: Tensor, d: Tensor, floor: float) -> tuple[Tensor, Tensor, Tensor]:
    """One step of the authors' never-cleared obstacle accumulator.

    Args:
        leak: (N, 3) [D_{t-1}, D_1 + ... + D_{t-1}, t - 1] (zeros before the first step).
        d: (N,) this step's sum of the XY distances to the obstacles.

    Returns:
        D_t = D_{t-1} + d (N,), the floored mean of D_1 .. D_t (N,), and the updated ``leak`` (N, 3).
    """
    acc = leak[:, 0] + d
    total = leak[:, 1] + acc
    count = leak[:, 2] + 1.0
    return acc, (total / count).clamp(min=floor), torch.stack((acc, total, count), dim=-1)


def _stand_on_gear(v: VehicleState, rest_height: float) -> VehicleState:
    """Ground contact of the landing gear: the body origin stays at least ``rest_height`` above the plane.

    The same inelastic, sticking contact as the simulator's plane at z = 0 (position clamped, linear and
    angular velocity zeroed), ``rest_height`` higher: the vehicle stands on the ground until its thrust
    exceeds its weight, as in Gazebo, instead of dropping from a ground spawn at 0.1 m.
    """
    z = v.pos[:, 2:3]
    contact = z < rest_height  # (N, 1)
    pos = torch.cat((v.pos[:, :2], z.clamp(min=rest_height)), dim=-1)
    vel = torch.where(contact, torch.zeros_like(v.vel), v.vel)
    omega = torch.where(contact, torch.zeros_like(v.omega), v.omega)
    return v._replace(pos=pos, vel=vel, omega=omega)


StepCore = Callable[[TaskState, Tensor, Tensor, Tensor], StepOutput]


def build_step_core(cfg: TaskConfig, vehicle: VehicleConfig, sim: SimConfig, geo: RotorGeometry) -> StepCore:
    """Build ``core(state, action (N, 4), white (R, N, 4), pool (N, K, FRESH_DIM)) -> StepOutput``.

    ``white`` holds the standard-normal motor-noise draws of the action's R = ``cfg.action_repeat``
    sub-steps; ``pool[i, resets[i] % K]`` is copy i's next episode start (`fresh_rows`). Per sub-step:
    command layer -> physics -> yaw target -> reward terms -> crash rules -> success hold -> time limit.
    A copy whose episode ended on a sub-step is frozen for the remaining sub-steps, so no terminal event
    is lost (the authors' action repeat lost those of the first sub-step). Then finished copies take
    their fresh start.

    The authors' variants of SPEC §10 that ``cfg`` selects (action rounding, truncated positions for
    reward and termination, their bearing and unwrapped yaw error, the terminal reward taken partly at
    the next start, the leaky obstacle accumulator, the success counter kept over resets) are settled
    here, when the core is built; with all of them off the numbers are those of the paper's variant.
    """
    physics = build_control_step(vehicle, sim, geo)
    mcfg = cfg.motor
    gain = mcfg.filter_gain(sim.dt)
    repeat = cfg.action_repeat
    n_obs = cfg.num_obstacles
    obstacles = cfg.obstacle_spec
    hit_distance = (obstacles.radius if obstacles else 0.0) + vehicle.collision_radius
    mean_floor = obstacles.mean_floor if obstacles else 1e-6
    cells = cfg.visitation_cells
    half, cell = cfg.visitation_half_width, cfg.visitation_cell
    rest_height = vehicle.ground_rest_height
    # The authors' variants (SPEC §10), each settled here so the step has no run-time switch.
    act_res, pos_trunc = cfg.action_resolution, cfg.position_truncation
    wrap_yaw = cfg.yaw_target == "atan2"
    leaky = bool(obstacles and obstacles.leaky)
    obstacle_weight = obstacles.reward_weight if obstacles else 0.0
    authors_terminal = cfg.terminal_reward == "authors"

    def start_terms(rows: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """At each copy's next start: r_yaw + r_vel, r_obs with a fresh accumulator, and D, each (N,)."""
        m = rows.shape[0]
        pos, quat, heading, obstacles, _ = torch.split(rows, list(_FRESH_SPLITS), dim=-1)
        _, roll, pitch, e_psi = relative_attitude(quat_to_rotmat(quat), heading, wrap_yaw)
        pos_r = _truncate(pos, pos_trunc)
        _, dist = obstacle_features(pos_r, obstacles.reshape(m, 3, 2), n_obs)
        d = dist.sum(-1)
        rest = rows.new_zeros(m, 3)  # a start is at rest: r_vel = 0
        t = reward_terms(pos_r, roll, pitch, e_psi, rest, rest, d, d.clamp(min=mean_floor), cfg)
        return t.r_yaw + t.r_vel, t.r_obs, d

    def core(state: TaskState, action: Tensor, white: Tensor, pool: Tensor) -> StepOutput:
        n = action.shape[0]
        goal = action.new_tensor(cfg.goal)
        zero = action.new_zeros(n)
        alive = torch.ones(n, dtype=torch.bool, device=action.device)
        slot = torch.remainder(state.resets, pool.shape[1])
        rows = torch.gather(pool, 1, slot.view(n, 1, 1).expand(n, 1, pool.shape[2])).squeeze(1)
        applied = torch.round(action / act_res) * act_res if act_res > 0 else action
        if authors_terminal:
            start_kept, start_obs_reward, start_d = start_terms(rows)
        for k in range(repeat):
            v0 = state.vehicle
            motor, omega_cmd = motor_layer_step(state.motor, applied, white[k], mcfg, gain)
            v1 = physics(v0, omega_cmd)
            if rest_height > 0:
                v1 = _stand_on_gear(v1, rest_height)
            rot = quat_to_rotmat(v1.quat)  # (N, 3, 3)
            vel_body = _to_body(rot, v1.vel)
            heading = desired_heading(v1.pos, goal, state.heading, cfg.yaw_freeze_half_width, cfg.yaw_target)
            rot_rel, roll, pitch, e_psi = relative_attitude(rot, heading, wrap_yaw)
            step = state.step + 1
            feats, dist = obstacle_features(v1.pos, state.obstacles, n_obs)  # (N, 9), (N, M)
            pos_r = _truncate(v1.pos, pos_trunc)  # the position that reward and termination see
            if pos_trunc > 0:
                _, dist = obstacle_features(pos_r, state.obstacles, n_obs)
            d_sum = dist.sum(-1)  # D
            dist_acc = state.obstacle_dist_sum + d_sum
            d_mean = (dist_acc / step.to(dist_acc.dtype)).clamp(min=mean_floor)
            leak = state.obstacle_leak
            d_num = d_sum
            if leaky:  # r_obs = w D_t / mean(D_1..D_t) of the never-cleared accumulator
                d_num, d_mean, leak = _leaky_obstacle_mean(state.obstacle_leak, d_sum, mean_floor)
            terms = reward_terms(
                pos_r, roll, pitch, e_psi, v1.vel, v1.omega, d_num, d_mean, cfg, dist, hit_distance,
                motor.command, state.obstacles[:, :n_obs],
            )  # fmt: skip
            rules = crash_rules(pos_r, roll, pitch, step, dist, cfg, hit_distance)
            crashed = rules.fired()
            hold = update_hold(state.hold, in_goal_region(pos_r, e_psi, cfg), cfg.hold_consecutive)
            success = (hold >= cfg.hold_steps) & ~crashed
            term = crashed | success
            trunc = (step >= cfg.time_limit) & ~term
            if authors_terminal:  # -10 / +500 replace r_pos + r_att; the rest is taken at the next start
                at_start = start_kept + start_obs_reward
                if leaky:  # the authors' accumulator took the start's D on the terminal step
                    num_s, mean_s, leak_s = _leaky_obstacle_mean(state.obstacle_leak, start_d, mean_floor)
                    at_start = start_kept + obstacle_weight * num_s / mean_s
                    leak = _select(term, leak_s, leak)
                r = torch.where(
                    crashed,
                    cfg.crash_reward + at_start,
                    torch.where(success, cfg.success_reward + at_start, terms.total()),
                )
            else:
                r = torch.where(
                    crashed, cfg.crash_reward, torch.where(success, cfg.success_reward, terms.total())
                )
            err = (v1.pos - goal).abs()
            obstacle_mean = d_sum / n_obs if n_obs > 0 else torch.full_like(zero, math.nan)
            metrics = torch.stack(
                (err[:, 0], err[:, 1], err[:, 2], roll.abs(), pitch.abs(), e_psi.abs(),
                 (v1.pos - goal).norm(dim=-1), obstacle_mean),
                dim=-1,
            )  # fmt: skip
            stepped = TaskState(
                v1, motor, heading, vel_body, state.obstacles, step, hold, dist_acc, leak, state.ret + r,
                state.metric_sums + metrics, state.resets,
            )  # fmt: skip
            obs_k = build_observation(
                v1.pos, vel_body, state.vel_body, rot_rel, v1.omega, v0.omega, motor.command, feats, goal,
                cfg.obs_position_resolution, cfg.goal_distance_obs,
            )  # fmt: skip
            ix = torch.floor((v1.pos[:, 0] + half) / cell).to(torch.int64)
            iy = torch.floor((v1.pos[:, 1] + half) / cell).to(torch.int64)
            inside = (ix >= 0) & (ix < cells) & (iy >= 0) & (iy < cells)
            index_k = ix.clamp(0, cells - 1) * cells + iy.clamp(0, cells - 1)
            reason_k = rules.reason()
            if k == 0:  # every copy is alive on the first sub-step: no selection needed
                state, obs, reward, terms_sum = stepped, obs_k, r, terms
                terminated, truncated, reason = term, trunc, reason_k
                crashed_any, hit_any, success_any = crashed, rules.obstacle, success
                visit_index, visit_weight = [index_k], [inside.to(torch.int64)]
            else:  # copies that ended on an earlier sub-step stay frozen at their terminal state
                state = select_state(alive, stepped, state)
                obs = _select(alive, obs_k, obs)
                reward = reward + torch.where(alive, r, zero)
                kept = (torch.where(alive, t, zero) for t in terms)
                terms_sum = RewardTerms(*(a + t for a, t in zip(terms_sum, kept, strict=True)))
                terminated = terminated | (alive & term)
                truncated = truncated | (alive & trunc)
                reason = torch.where(alive & crashed, reason_k, reason)
                crashed_any = crashed_any | (alive & crashed)
                hit_any = hit_any | (alive & rules.obstacle)
                success_any = success_any | (alive & success)
                visit_index.append(index_k)
                visit_weight.append((alive & inside).to(torch.int64))
            alive = alive & ~(term | trunc)

        done = terminated | truncated
        steps_f = state.step.clamp(min=1).to(reward.dtype)
        episode = EpisodeStats(
            done=done,
            ret=state.ret,
            length=torch.div(state.step + (repeat - 1), repeat, rounding_mode="floor"),
            crashed=crashed_any,
            crash_reason=reason,
            obstacle_hit=hit_any,
            success=success_any,
            means=state.metric_sums / steps_f[:, None],
        )
        fresh, fresh_obs = unpack_fresh(rows, state.resets + 1)
        if cfg.hold_across_episodes:  # the authors' success counter was never restarted
            fresh = fresh._replace(hold=state.hold)
        if leaky:  # nor was their obstacle accumulator
            fresh = fresh._replace(obstacle_leak=state.obstacle_leak)
        return StepOutput(
            state=select_state(done, fresh, state),
            obs=_select(done, fresh_obs, obs),
            reward=reward,
            terminated=terminated,
            truncated=truncated,
            final_obs=obs,
            terms=terms_sum,
            episode=episode,
            visit_index=torch.stack(visit_index),
            visit_weight=torch.stack(visit_weight),
            actions_finite=torch.isfinite(action).all(),
        )

    return core
