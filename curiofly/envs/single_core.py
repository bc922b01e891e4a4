"""The fast path of the single Gymnasium env: one copy's step as one compiled scalar function (numba).

Why: at N = 1 the batched env's step (`curiofly.envs.core`) is a few hundred torch ops of one to four
elements each, and each op costs microseconds of dispatch, so a step takes ~2 ms (about 460 steps/s) while
its arithmetic is a few thousand flops. Here the same step -- command layer, motor model at
``motor_substeps``, RK4 (or semi-implicit Euler) with rotor drag and rolling moment, ground contact and the
landing-gear rest height, yaw target, obstacle features, reward terms, crash rules, success hold, time
limit, observation (position rounded), visitation grid, episode statistics and the automatic reset -- is
written out on scalars in one ``numba.njit`` function, compiled once per state dtype and cached on disk
(``cache=True``); a call costs a few microseconds, and the Python around it (action checks, info dicts)
dominates. numba is imported only when a single env is built, so ``import curiofly`` does not pay for it.

What stays with the batched env (`BatchedQuadEnv` with N = 1, which the single env keeps): seeding, the
pool of pre-drawn episode starts and its refills, the motor-noise blocks, and `reset`. The kernel reads
the same pool rows and noise draws as the batched core, so a seed gives the same episodes on both paths.

Precision: the kernel computes in float64 and stores its state in ``SimConfig.dtype`` after every
environment step (float32 by default, as the batched state), so it matches the batched env to float32
rounding, not bit for bit (tests/envs/test_single_core.py states the tolerances).

Config switches: the kernel implements the fields listed in `IMPLEMENTED`; spawn-only fields are drawn by
the batched env and need nothing here. `unsupported_fields` names every other field that differs from its
default (a switch added later, such as an authors' variant), and the single env then takes the batched path
(or raises with ``fast=True``), so a new switch cannot silently diverge.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np
import torch

from curiofly.config import (
    HoverConfig,
    L2FCConfig,
    MotorLayerConfig,
    SimConfig,
    TaskConfig,
    VehicleConfig,
)
from curiofly.dynamics.state import VehicleState
from curiofly.envs.batched import METRIC_KEYS
from curiofly.envs.core import NUM_METRICS, TaskState
from curiofly.envs.motor_layer import MotorLayerState
from curiofly.envs.observation import OBS_DIM
from curiofly.envs.reward import REWARD_TERMS

__all__ = ["IMPLEMENTED", "SingleCore", "SingleStep", "unsupported_fields"]

# --------------------------------------------------------------------------------------- config switches

_SPAWN_ONLY = frozenset(
    {  # read only by the start sampler (the batched env's pool): nothing to do in the kernel
        "spawn_yaw_half_range", "spawn_tilt_deg", "spawn_inner_half_width", "spawn_outer_half_width",
        "stagger_sectors", "ground_spawn_probability", "ground_spawn_z", "spawn_z_range",
        "obstacle_fraction_numerators", "obstacle_fraction_denominator", "obstacle_first_on_line",
        "obstacle_offset_half_width", "obstacle_min_separation", "obstacle_min_dist_spawn",
        "obstacle_min_dist_goal", "obstacle_max_draws", "obstacle_check_first", "spawn_radius",
        "spawn_min_z",
    }
)  # fmt: skip
_TASK = frozenset(
    {
        "goal", "yaw_freeze_half_width", "obs_position_resolution", "ground_rest_height",
        "reward_pos_scale", "reward_pos_norm_xy", "reward_pos_norm_z", "reward_pos_limit_xy",
        "reward_pos_limit_z", "reward_pos_outside", "reward_att_deg_divisor", "reward_yaw_weight",
        "reward_lin_vel_weight", "reward_ang_vel_weight", "crash_reward", "success_reward", "max_altitude",
        "arena_half_width", "max_tilt_deg", "tilt_check_altitude", "ground_altitude", "grace_steps",
        "success_half_width_xy", "success_half_height", "success_max_yaw_error", "hold_steps",
        "hold_consecutive", "time_limit", "action_repeat", "motor", "visitation_half_width",
        "visitation_cell", "obstacles", "obstacle_radius", "reward_obstacle_weight",
        "reward_obstacle_mean_floor",
    }
)  # fmt: skip
_VEHICLE = frozenset(
    {
        "mass", "inertia", "arm_length", "rotor_height", "motor_constant", "moment_constant",
        "rotor_drag_coefficient", "rolling_moment_coefficient", "time_constant_up", "time_constant_down",
        "max_rotor_speed", "gravity", "collision_radius", "ground_rest_height",
    }
)  # fmt: skip
IMPLEMENTED: dict[type, frozenset[str]] = {
    L2FCConfig: _TASK | _SPAWN_ONLY,
    HoverConfig: _TASK | _SPAWN_ONLY,
    MotorLayerConfig: frozenset(
        {"damping_time", "noise_theta", "noise_sigma", "speed_scale", "min_speed", "max_speed"}
    ),
    SimConfig: frozenset({"dt", "substeps", "motor_substeps", "integrator", "dtype", "compile"}),
    VehicleConfig: _VEHICLE,
}
"""Config fields the fast path implements, per config class. Any other field must keep its default."""


def unsupported_fields(cfg: TaskConfig, sim: SimConfig, vehicle: VehicleConfig) -> list[str]:
    """Names (``Class.field``) of the settings the fast path does not implement: fields outside
    `IMPLEMENTED` that differ from their defaults, or a config class it does not know."""
    out: list[str] = []
    for obj in (cfg, cfg.motor, sim, vehicle):
        known = IMPLEMENTED.get(type(obj))
        if known is None:
            out.append(type(obj).__name__)
            continue
        for f in dataclasses.fields(obj):
            if f.name in known:
                continue
            if f.default is not dataclasses.MISSING:
                default: Any = f.default
            elif f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            else:
                out.append(f"{type(obj).__name__}.{f.name}")
                continue
            if getattr(obj, f.name) != default:
                out.append(f"{type(obj).__name__}.{f.name}")
    return out


# --------------------------------------------------------------------------------------------- API


_CARRIED = frozenset(
    {"vehicle", "motor", "heading", "vel_body", "obstacles", "step", "hold", "obstacle_dist_sum", "ret",
     "metric_sums", "resets"}
)  # fmt: skip
"""`TaskState` fields the kernel carries (see the layout in `curiofly.envs.single_kernel`)."""


class SingleStep(NamedTuple):
    """What `SingleCore.step` returns: numpy arrays in the state's dtype and Python scalars."""

    obs: np.ndarray  # (38,) after the automatic reset where the episode ended
    final_obs: np.ndarray  # (38,) before the reset
    reward: float
    terminated: bool
    truncated: bool
    terms: dict[str, float]  # every reward term, summed over the sub-steps (the shaping terms 0 here)
    episode: (
        dict[str, Any] | None
    )  # `curiofly.envs.EPISODE_KEYS` -> scalar where the episode ended, else None


class SingleCore:
    """One copy's task state as numpy arrays, stepped by the compiled kernel (`curiofly.envs.single_kernel`).

    Args:
        cfg, sim, vehicle: the configs.

    Raises:
        ValueError: if a setting is not implemented here (see `unsupported_fields`).
        ImportError: without numba.
    """

    def __init__(self, cfg: TaskConfig, sim: SimConfig, vehicle: VehicleConfig) -> None:
        bad = unsupported_fields(cfg, sim, vehicle)
        if bad:
            raise ValueError(
                f"the single env's fast path does not implement {', '.join(bad)}; build the env with "
                "fast=False (the batched path) for these settings"
            )
        from curiofly.envs import single_kernel as sk  # imports numba

        self._sk = sk
        self.dtype = np.float64 if sim.dtype == "float64" else np.float32
        self.fstate = np.zeros(sk.F_DIM, dtype=self.dtype)  # (F,) layout in single_kernel
        self.istate = np.zeros(3, dtype=np.int64)  # episode step, success hold, resets
        self._out = np.zeros(sk.OUT_DIM, dtype=self.dtype)
        self._fparams, self._iparams, self._means = sk.params(cfg, sim, vehicle)
        self._extra: dict[str, torch.Tensor] = {}  # TaskState fields the kernel does not carry

    # ------------------------------------------------------------------------------- state exchange

    def load(self, state: TaskState) -> None:
        """Take copy 0 of a batched `TaskState`.

        Fields the kernel does not carry (added to `TaskState` for a switch it refuses, so constant
        while it runs) are kept as loaded and handed back by `task_state`.
        """
        v, m = state.vehicle, state.motor
        parts = (v.pos, v.quat, v.vel, v.omega, v.rotor_speed, m.filtered, m.noise, m.command,
                 state.heading, state.vel_body, state.obstacles, state.obstacle_dist_sum, state.ret,
                 state.metric_sums)  # fmt: skip
        flat = torch.cat([t[:1].reshape(-1).to(torch.float64) for t in parts]).cpu().numpy()
        self.fstate[:] = flat
        self.istate[:] = [int(state.step[0]), int(state.hold[0]), int(state.resets[0])]
        self._extra = {k: t[:1].clone() for k, t in state._asdict().items() if k not in _CARRIED}

    def task_state(self, device: torch.device, dtype: torch.dtype) -> TaskState:
        """The state as a batched `TaskState` with N = 1 (after a `load`)."""
        sk = self._sk
        f = torch.from_numpy(self.fstate.copy()).to(device=device, dtype=dtype)[None]  # (1, F)
        i = torch.from_numpy(self.istate.copy()).to(device=device)

        def cut(start: int, size: int) -> torch.Tensor:
            return f[:, start : start + size]

        return TaskState(
            vehicle=VehicleState(
                cut(sk.POS, 3), cut(sk.QUAT, 4), cut(sk.VEL, 3), cut(sk.OMEGA, 3), cut(sk.ROTOR, 4)
            ),
            motor=MotorLayerState(cut(sk.FILT, 4), cut(sk.NOISE, 4), cut(sk.CMD, 4)),
            heading=cut(sk.HEAD, 2),
            vel_body=cut(sk.VBODY, 3),
            obstacles=cut(sk.OBST, 6).reshape(1, 3, 2),
            step=i[sk.STEP : sk.STEP + 1],
            hold=i[sk.HOLD : sk.HOLD + 1],
            obstacle_dist_sum=f[:, sk.DSUM],
            ret=f[:, sk.RET],
            metric_sums=cut(sk.METRICS, NUM_METRICS),
            resets=i[sk.RESETS : sk.RESETS + 1],
            **{k: t.to(device) for k, t in self._extra.items()},
        )

    @property
    def resets(self) -> int:
        """Episode starts consumed so far (the spawn-cycle position)."""
        return int(self.istate[self._sk.RESETS])

    @property
    def pos(self) -> np.ndarray:
        """(3,) world position, m."""
        return self.fstate[self._sk.POS : self._sk.POS + 3]

    @property
    def quat(self) -> np.ndarray:
        """(4,) unit quaternion (w, x, y, z), body to world."""
        return self.fstate[self._sk.QUAT : self._sk.QUAT + 4]

    @property
    def heading(self) -> np.ndarray:
        """(2,) (cos, sin) of the desired yaw."""
        return self.fstate[self._sk.HEAD : self._sk.HEAD + 2]

    @property
    def obstacles(self) -> np.ndarray:
        """(3, 2) obstacle centres, m."""
        return self.fstate[self._sk.OBST : self._sk.OBST + 6].reshape(3, 2)

    # ------------------------------------------------------------------------------------------ step

    def step(self, action: np.ndarray, white: np.ndarray, pool: np.ndarray, visit: np.ndarray) -> SingleStep:
        """One agent step (``action_repeat`` environment steps), with the automatic reset.

        Args:
            action: (4,) in the state's dtype (clipped to [-1, 1] inside).
            white: (R, 4) standard-normal motor-noise draws of the step's sub-steps.
            pool: (K, FRESH_DIM) pre-drawn episode starts (`curiofly.envs.core.fresh_rows`).
            visit: (C * C,) int64 visitation counts, added to in place.

        Raises:
            ValueError: if an action entry is not finite (nothing is changed then).
        """
        sk, out = self._sk, self._out
        args = (
            self.fstate,
            self.istate,
            action,
            white,
            pool,
            visit,
            self._fparams,
            self._iparams,
            self._means,
        )
        if not sk.kernel(*args, out):
            raise ValueError(f"action of shape (4,) must be finite, got {np.asarray(action).tolist()}")
        terminated, truncated = bool(out[sk.O_TERM]), bool(out[sk.O_TRUNC])
        # The kernel has the paper's five terms; the shaping terms are off whenever it runs.
        terms = dict.fromkeys(REWARD_TERMS, 0.0)
        terms.update(zip(REWARD_TERMS[:5], out[sk.O_TERMS : sk.O_TERMS + 5].tolist(), strict=True))
        episode = None
        if terminated or truncated:
            episode = {
                "done": True,
                "return": float(out[sk.O_RET]),
                "length": int(out[sk.O_LEN]),
                "crashed": bool(out[sk.O_CRASHED]),
                "crash_reason": int(out[sk.O_REASON]),
                "obstacle_hit": bool(out[sk.O_HIT]),
                "success": bool(out[sk.O_SUCCESS]),
            }
            means = out[sk.O_MEANS : sk.O_MEANS + NUM_METRICS].tolist()
            episode.update(zip(METRIC_KEYS, means, strict=True))
        return SingleStep(
            obs=out[sk.O_OBS : sk.O_OBS + OBS_DIM].copy(),
            final_obs=out[sk.O_FINAL : sk.O_FINAL + OBS_DIM].copy(),
            reward=float(out[sk.O_REWARD]),
            terminated=terminated,
            truncated=truncated,
            terms=terms,
            episode=episode,
        )
