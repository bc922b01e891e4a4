"""Single-copy Gymnasium environments ``curiofly/L2FC-v0`` and ``curiofly/Hover-v0`` (numpy float32).

An adapter over `BatchedQuadEnv` with N = 1, which seeds, draws the episode starts and the motor noise,
and resets. The step takes the fast path (`curiofly.envs.single_core`: the same step compiled on scalars
with numba, tens of times faster at N = 1) on CPU where the config is one it implements, else the batched
env's own step. Every constant of the task is a constructor keyword:
``gymnasium.make("curiofly/L2FC-v0", hold_steps=100)`` sets `L2FCConfig.hold_steps` (the config's field
docstrings give each default).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections import deque
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from curiofly.config import HoverConfig, L2FCConfig, SimConfig, TaskConfig, VehicleConfig
from curiofly.dynamics.rotations import euler_from_quat
from curiofly.envs.batched import BatchedQuadEnv
from curiofly.envs.core import TaskState
from curiofly.envs.observation import ACT_DIM, OBS_DIM

if TYPE_CHECKING:
    from curiofly.envs.single_core import SingleCore

__all__ = ["SINGLE_POOL_SIZE", "HoverEnv", "L2FCEnv", "QuadEnv", "task_config"]

SINGLE_POOL_SIZE = 1024
"""Default pool of pre-drawn episode starts of the single env (the batched env's default is 16): a refill
costs about as much as a hundred fast steps at N = 1, so it is done once every 1024 steps."""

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
        compile: torch.compile the batched env's step (off by default: compiling takes tens of seconds);
            True implies the batched path.
        fast: step with the fast path (`curiofly.envs.single_core`). None (default): where it can (CPU,
            ``compile`` off, numba importable, every setting implemented), else the batched path, with
            a warning when a config setting is the reason. True: raise ValueError where it cannot.
            False: always the batched path.
        pool_size: pre-drawn episode starts of the batched env (`BatchedQuadEnv`'s ``pool_size``). The
            pool is refilled every ``pool_size`` steps, and a refill costs about as much as a hundred fast
            steps whatever its size, hence the large default. A seed gives the episodes of
            ``BatchedQuadEnv(config, 1, pool_size=pool_size)`` with that seed, on either path.

    On the fast path, ``self.env`` (the batched env) holds the pool of starts, the motor noise and the
    visitation grid, and its ``state`` is brought up to date only at `reset`: read `state` here instead.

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
        fast: bool | None = None,
        pool_size: int = SINGLE_POOL_SIZE,
        **overrides: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        cfg = task_config(task, config, overrides)
        self.env = BatchedQuadEnv(
            cfg, 1, device=device, sim=sim, vehicle=vehicle, compile=compile, pool_size=pool_size
        )
        self.config = cfg
        self.render_mode = render_mode
        self.observation_space = observation_space()
        self.action_space = action_space()
        step_s = self.env.sim.dt * cfg.action_repeat
        self.metadata = {**self.metadata, "render_fps": max(1, round(1.0 / step_s))}
        self._trail: deque[np.ndarray] = deque(maxlen=300)  # recent positions (rendering only)
        self._view: tuple[np.ndarray, float, np.ndarray] | None = None  # an ended episode's last frame
        self._core = self._fast_core(fast, device, compile)  # None: the batched env steps
        if self._core is not None:
            # numpy views of the batched env's buffers (shared memory): its pool refills write in place
            self._pool = self.env._pool.numpy()[0]  # (K, FRESH_DIM)
            self._visit = self.env._visitation.view(-1).numpy()  # (C * C,)
            self._white = self.env._noise.numpy()[:, :, 0]  # (K, R, 4), replaced at every draw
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
            if self._core is not None and seed is None:  # the batched reset continues from our state
                self.env.state = self._core.task_state(self.env.device, self.env.dtype)
            obs = self.env.reset(seed=seed)[0][0].cpu().numpy()
            if self._core is not None:
                assert self.env.state is not None
                self._core.load(self.env.state)
                self._white = self.env._noise.numpy()[:, :, 0]
        self._next_obs = None
        if self.render_mode is not None:
            self._trail.clear()
            self._trail.append(self._position().copy())
        self._view = None
        return obs.astype(np.float32), {}

    @property
    def state(self) -> TaskState:
        """The task state (a batched `TaskState` with N = 1; a copy on the fast path)."""
        if self.env.state is None:
            raise RuntimeError("call reset() first")
        if self._core is not None:
            return self._core.task_state(self.env.device, self.env.dtype)
        return self.env.state

    @property
    def fast(self) -> bool:
        """True where the fast path steps this env."""
        return self._core is not None

    def _fast_core(self, fast: bool | None, device: str, compile: bool) -> SingleCore | None:
        """The fast path's `SingleCore`, or None for the batched path (see ``fast`` in the class doc)."""
        if fast is False:
            return None
        from curiofly.envs.single_core import SingleCore, unsupported_fields

        why = []
        if torch.device(device).type != "cpu":
            why.append(f"device={device!r} (it runs on CPU)")
        if compile:
            why.append("compile=True (that compiles the batched step)")
        bad = unsupported_fields(self.config, self.env.sim, self.env.vehicle)
        if bad:
            why.append(f"settings it does not implement: {', '.join(bad)}")
        if not why:
            try:
                return SingleCore(self.config, self.env.sim, self.env.vehicle)
            except (ImportError, RuntimeError) as exc:  # no numba, or numba cannot compile/cache here
                why.append(f"numba is not usable ({exc!r:.200})")
        if fast:
            raise ValueError(f"fast=True but the single env's fast path cannot run: {'; '.join(why)}")
        if bad or any(w.startswith("numba") for w in why):  # not the caller's explicit choice: say so
            warnings.warn(
                "the single env takes the batched path (far slower at N = 1, see docs/simulator.md): "
                + "; ".join(why),
                stacklevel=4,
            )
        return None

    def _position(self) -> np.ndarray:
        if self._core is not None:
            return self._core.pos
        assert self.env.state is not None
        return self.env.state.vehicle.pos[0].cpu().numpy()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.asarray(action)
        if a.shape != (ACT_DIM,):
            raise ValueError(f"action must have shape ({ACT_DIM},), got {a.shape}")
        if a.dtype.kind != "f":
            raise ValueError(f"action of shape ({ACT_DIM},) must be floating-point, got dtype {a.dtype}")
        if self._core is not None:
            return self._step_fast(a)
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
            if self.render_mode is not None:
                heading = before.heading[0].cpu().numpy()
                self._view = self._end_view(out_obs, heading, before.obstacles[0].cpu().numpy())
            self._next_obs = obs[0].cpu().numpy()
        else:
            out_obs = obs[0].cpu().numpy()
            self._view = None
            self._next_obs = None  # stepped on past an episode end: that start is in use now
        if self.render_mode is not None:
            self._trail.append(out_obs[0:3].copy())
        return out_obs.astype(np.float32), float(reward[0]), term, trunc, out_info

    def _step_fast(self, a: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """`step` on the fast path, with the batched env's bookkeeping of `BatchedQuadEnv.step`: the pool
        refill and a new motor-noise block every K steps."""
        core, env = self._core, self.env
        assert core is not None
        if env._block_pos == env.pool_size:
            env._refill_used(torch.tensor([core.resets], device=env.device))
            env._draw_noise()
            self._white = env._noise.numpy()[:, :, 0]
        if self.render_mode is not None:
            heading, obstacles = core.heading.copy(), core.obstacles.copy()
        out = core.step(
            np.ascontiguousarray(a, dtype=core.dtype), self._white[env._block_pos], self._pool, self._visit
        )
        env._block_pos += 1
        info: dict[str, Any] = {"reward_terms": out.terms}
        if out.terminated or out.truncated:
            info["episode"] = out.episode
            obs = out.final_obs  # the last observation of the episode; the next start waits for `reset`
            self._next_obs = out.obs
            if self.render_mode is not None:
                self._view = self._end_view(obs, heading, obstacles)
        else:
            obs = out.obs
            self._view = None
            self._next_obs = None
        if self.render_mode is not None:
            self._trail.append(obs[0:3].copy())
        return obs.astype(np.float32, copy=False), out.reward, out.terminated, out.truncated, info

    @staticmethod
    def _end_view(
        obs: np.ndarray, heading: np.ndarray, obstacles: np.ndarray
    ) -> tuple[np.ndarray, float, np.ndarray]:
        """What `render` shows after an episode ended: its last position, yaw and obstacles."""
        yaw_err = float(np.arctan2(obs[12], obs[9]))  # rotation entries r10, r00
        psi_d = math.atan2(float(heading[1]), float(heading[0]))
        return obs[0:3].copy(), yaw_err + psi_d, obstacles

    def render(self) -> np.ndarray | None:
        """An RGB frame (height, width, 3) uint8 in ``rgb_array`` mode, else None."""
        if self.render_mode != "rgb_array":
            return None
        from curiofly.envs.render import render_task_frame

        if self.env.state is None:
            self.reset()
        if self._view is not None:
            pos, yaw, obstacles = self._view
        else:
            state = self.state
            pos = state.vehicle.pos[0].cpu().numpy()
            yaw = float(euler_from_quat(state.vehicle.quat[:1])[2][0])
            obstacles = state.obstacles[0].cpu().numpy()
        trail = np.stack(self._trail) if self._trail else None
        return render_task_frame(self.config, self.env.vehicle, pos, yaw, obstacles, trail)

    def close(self) -> None:
        self._trail.clear()


class L2FCEnv(QuadEnv):
    """``curiofly/L2FC-v0``: `QuadEnv` with ``task="l2fc"``; keywords are `L2FCConfig` fields."""

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        super().__init__("l2fc", render_mode=render_mode, **kwargs)


class HoverEnv(QuadEnv):
    """``curiofly/Hover-v0``: `QuadEnv` with ``task="hover"``; keywords are `HoverConfig` fields."""

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        super().__init__("hover", render_mode=render_mode, **kwargs)
