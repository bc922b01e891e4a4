"""Single-copy Gymnasium environments ``curiofly/L2FC-v0`` and ``curiofly/Hover-v0`` (numpy float32).

A thin adapter over `BatchedQuadEnv` with N = 1 (eager unless ``compile=True``). Every constant of the
task is a constructor keyword: ``gymnasium.make("curiofly/L2FC-v0", hold_steps=100)`` sets
`L2FCConfig.hold_steps` (the config's field docstrings give each default).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from curiofly.config import HoverConfig, L2FCConfig, SimConfig, TaskConfig, VehicleConfig
from curiofly.dynamics.rotations import euler_from_quat
from curiofly.envs.batched import BatchedQuadEnv
from curiofly.envs.observation import ACT_DIM, OBS_DIM

__all__ = ["HoverEnv", "L2FCEnv", "QuadEnv", "task_config"]

_TASKS: dict[str, type[TaskConfig]] = {"l2fc": L2FCConfig, "hover": HoverConfig}


def task_config(task: str, config: TaskConfig | None, overrides: dict[str, Any]) -> TaskConfig:
    """The task's config: ``config`` (or the defaults) with ``overrides`` applied field by field.

    Raises:
        ValueError: for an unknown task, a config of the wrong type or an unknown field name.
    """
    if task not in _TASKS:
        raise ValueError(f"task must be one of {sorted(_TASKS)}, got {task!r}")
    cls = _TASKS[task]
    base = config if config is not None else cls()
    if not isinstance(base, cls):
        raise ValueError(f"config for task {task!r} must be a {cls.__name__}, got {type(base).__name__}")
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} field(s) {unknown}; valid: {sorted(known)}")
    return dataclasses.replace(base, **overrides) if overrides else base


def observation_space() -> spaces.Box:
    """Box of the 38-entry observation (unbounded, float32)."""
    return spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float32)


def action_space() -> spaces.Box:
    """Box [-1, 1]^4, float32."""
    return spaces.Box(-1.0, 1.0, shape=(ACT_DIM,), dtype=np.float32)


class QuadEnv(gym.Env[np.ndarray, np.ndarray]):
    """One copy of a task as a `gymnasium.Env`.

    Args:
        task: ``"l2fc"`` or ``"hover"``.
        render_mode: None or ``"rgb_array"`` (top and side views).
        config: the task's config; ``**overrides`` then replace single fields of it.
        sim: time stepping; vehicle: vehicle constants.
        device: torch device of the underlying batched env.
        compile: torch.compile its step (off by default: compiling takes tens of seconds; on, a step
            costs ~0.3 ms instead of ~3 ms on CPU).

    ``step`` returns the last observation of an episode that ended (call `reset` next); ``info`` has
    ``reward_terms`` every step and ``episode`` (scalars, see `curiofly.envs.EPISODE_KEYS`) at the end.
    An unseeded `reset` after an episode end starts the episode the batched env has already drawn, so
    successive episodes are those of `BatchedQuadEnv` with N = 1 (spawn cells 1, 2, ..., 12, 1, ...);
    ``reset(seed=S)`` restarts the streams and the cell cycle.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(
        self,
        task: str = "l2fc",
        render_mode: str | None = None,
        config: TaskConfig | None = None,
        sim: SimConfig | None = None,
        vehicle: VehicleConfig | None = None,
        device: str = "cpu",
        compile: bool = False,
        **overrides: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        cfg = task_config(task, config, overrides)
        self.env = BatchedQuadEnv(cfg, 1, device=device, sim=sim, vehicle=vehicle, compile=compile)
        self.config = cfg
        self.render_mode = render_mode
        self.observation_space = observation_space()
        self.action_space = action_space()
        step_s = self.env.sim.dt * cfg.action_repeat
        self.metadata = {**self.metadata, "render_fps": max(1, round(1.0 / step_s))}
        self._trail: list[np.ndarray] = []
        self._view: tuple[np.ndarray, float, torch.Tensor] | None = None  # an ended episode's last frame
        # After an episode ended, the batched env has already started the next one (its auto-reset):
        # that start's observation, handed out by the next unseeded `reset` instead of drawing another.
        self._next_obs: np.ndarray | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is None and self.env.state is None:
            seed = int(self.np_random.integers(2**31))  # gymnasium's convention: unseeded is random
        if seed is None and self._next_obs is not None:
            # Take the episode the batched env auto-reset to: drawing another start here would skip one
            # spawn cell per episode (the cycle 1, 3, 5, ... of issue 10).
            obs = self._next_obs
        else:
            obs = self.env.reset(seed=seed)[0][0].cpu().numpy()
        self._next_obs = None
        assert self.env.state is not None
        self._trail = [self.env.state.vehicle.pos[0].cpu().numpy().copy()]
        self._view = None
        return obs.astype(np.float32), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.asarray(action)
        if a.shape != (ACT_DIM,):
            raise ValueError(f"action must have shape ({ACT_DIM},), got {a.shape}")
        if not np.issubdtype(a.dtype, np.floating):
            raise ValueError(f"action of shape ({ACT_DIM},) must be floating-point, got dtype {a.dtype}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action of shape ({ACT_DIM},) must be finite, got {a.tolist()}")
        before = self.env.state
        obs, reward, terminated, truncated, info = self.env.step(torch.from_numpy(a[None].copy()))
        term, trunc = bool(terminated[0]), bool(truncated[0])
        out_info: dict[str, Any] = {"reward_terms": {k: float(v[0]) for k, v in info["reward_terms"].items()}}
        if term or trunc:
            # The batched env has already reset this copy; show and return the episode's last state.
            out_obs = info["final_obs"][0].cpu().numpy()
            out_info["episode"] = {k: v[0].item() for k, v in info["episode"].items()}
            assert before is not None
            yaw_err = float(np.arctan2(out_obs[12], out_obs[9]))  # rotation entries r10, r00
            psi_d = float(torch.atan2(before.heading[0, 1], before.heading[0, 0]))
            self._view = (out_obs[0:3].copy(), yaw_err + psi_d, before.obstacles[0])
            self._next_obs = obs[0].cpu().numpy()
        else:
            out_obs = obs[0].cpu().numpy()
            self._view = None
            self._next_obs = None  # stepped on past an episode end: that start is in use now
        self._trail = (self._trail + [out_obs[0:3].copy()])[-300:]
        return out_obs.astype(np.float32), float(reward[0]), term, trunc, out_info

    def render(self) -> np.ndarray | None:
        """An RGB frame (height, width, 3) uint8 in ``rgb_array`` mode, else None."""
        if self.render_mode != "rgb_array":
            return None
        from curiofly.envs.render import render_frame

        if self.env.state is None:
            self.reset()
        state = self.env.state
        assert state is not None
        if self._view is not None:
            pos, yaw, obstacles = self._view
        else:
            pos = state.vehicle.pos[0].cpu().numpy()
            yaw = float(euler_from_quat(state.vehicle.quat[:1])[2][0])
            obstacles = state.obstacles[0]
        cfg = self.config
        trail = np.stack(self._trail) if self._trail else None
        return render_frame(
            pos=pos,
            yaw=yaw,
            obstacles=obstacles[: cfg.num_obstacles].cpu().numpy(),
            goal=cfg.goal,
            arena_half_width=cfg.arena_half_width,
            max_altitude=cfg.max_altitude,
            obstacle_radius=getattr(cfg, "obstacle_radius", 0.25),
            vehicle_radius=self.env.vehicle.collision_radius,
            success_half_width=cfg.success_half_width_xy,
            trail=trail,
        )

    def close(self) -> None:
        self._trail = []


class L2FCEnv(QuadEnv):
    """``curiofly/L2FC-v0``: `QuadEnv` with ``task="l2fc"``; keywords are `L2FCConfig` fields."""

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        super().__init__("l2fc", render_mode=render_mode, **kwargs)


class HoverEnv(QuadEnv):
    """``curiofly/Hover-v0``: `QuadEnv` with ``task="hover"``; keywords are `HoverConfig` fields."""

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        super().__init__("hover", render_mode=render_mode, **kwargs)
