"""`gymnasium.vector.VectorEnv` over the batched env: numpy at the edge, same-step autoreset.

``gymnasium.make_vec("curiofly/L2FC-v0", num_envs=N, vectorization_mode="vector_entry_point")`` returns
an `L2FCVectorEnv`. A copy whose episode ends is reset inside the same ``step`` (AutoresetMode.SAME_STEP):
the returned observation is the new episode's first, the last one is in ``info["final_obs"]``.

``info`` (numpy, one row per copy): ``final_obs`` (N, 38) float32 with mask ``_final_obs`` (N,) bool;
``reward_terms`` (one (N,) array per term of `curiofly.envs.REWARD_TERMS`); ``episode`` (a dict of
(N,) arrays, `curiofly.envs.EPISODE_KEYS`) with mask ``_episode``. Rows outside a mask repeat the
current observation / hold stale statistics.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from curiofly.config import SimConfig, TaskConfig, VehicleConfig
from curiofly.envs.batched import BatchedQuadEnv
from curiofly.envs.gym_env import action_space, observation_space, task_config
from curiofly.envs.observation import ACT_DIM

__all__ = ["HoverVectorEnv", "L2FCVectorEnv", "QuadVectorEnv"]


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().cpu().numpy()


class QuadVectorEnv(VectorEnv):
    """N copies of a task as a Gymnasium vector env.

    Args:
        num_envs: N.
        task: ``"l2fc"`` or ``"hover"``.
        device: torch device of the batched env.
        compile: torch.compile the step core (None: on from 256 copies).
        render_mode: None or ``"rgb_array"`` (renders copy 0).
        config: the task's config; ``**overrides`` then replace single fields of it.
        sim: time stepping; vehicle: vehicle constants.
    """

    metadata: dict[str, Any] = {
        "autoreset_mode": AutoresetMode.SAME_STEP,
        "render_modes": ["rgb_array"],
        "render_fps": 100,
    }

    def __init__(
        self,
        num_envs: int,
        task: str = "l2fc",
        device: str = "cpu",
        compile: bool | None = None,
        render_mode: str | None = None,
        config: TaskConfig | None = None,
        sim: SimConfig | None = None,
        vehicle: VehicleConfig | None = None,
        **overrides: Any,
    ) -> None:
        if render_mode is not None and render_mode != "rgb_array":
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        cfg = task_config(task, config, overrides)
        self.env = BatchedQuadEnv(cfg, num_envs, device=device, sim=sim, vehicle=vehicle, compile=compile)
        self.config = cfg
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.single_observation_space = observation_space()
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        fps = max(1, round(1.0 / (self.env.sim.dt * cfg.action_repeat)))
        self.metadata = {**self.metadata, "render_fps": fps}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is None and self.env.state is None:
            seed = int(self.np_random.integers(2**31))
        obs, _ = self.env.reset(seed=seed)
        return _np(obs).astype(np.float32, copy=False), {}

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        a = actions if isinstance(actions, torch.Tensor) else torch.from_numpy(np.asarray(actions))
        if tuple(a.shape) != (self.num_envs, ACT_DIM):
            raise ValueError(f"actions must have shape ({self.num_envs}, {ACT_DIM}), got {tuple(a.shape)}")
        obs, reward, terminated, truncated, info = self.env.step(a)
        done = _np(terminated | truncated)
        out_info: dict[str, Any] = {
            "final_obs": _np(info["final_obs"]),
            "_final_obs": done,
            "reward_terms": {k: _np(v) for k, v in info["reward_terms"].items()},
            "episode": {k: _np(v) for k, v in info["episode"].items()},
            "_episode": done.copy(),
        }
        return _np(obs), _np(reward), _np(terminated), _np(truncated), out_info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """A one-frame tuple showing copy 0 in ``rgb_array`` mode, else None."""
        if self.render_mode != "rgb_array":
            return None
        from curiofly.dynamics.rotations import euler_from_quat
        from curiofly.envs.render import render_task_frame

        state = self.env.state
        if state is None:
            self.reset()
            state = self.env.state
        assert state is not None
        yaw = float(euler_from_quat(state.vehicle.quat[:1])[2][0])
        pos, obstacles = _np(state.vehicle.pos[0]), _np(state.obstacles[0])
        return (render_task_frame(self.config, self.env.vehicle, pos, yaw, obstacles),)


class L2FCVectorEnv(QuadVectorEnv):
    """Vector entry point of ``curiofly/L2FC-v0``; keywords are `L2FCConfig` fields."""

    def __init__(self, num_envs: int, **kwargs: Any) -> None:
        super().__init__(num_envs, task="l2fc", **kwargs)


class HoverVectorEnv(QuadVectorEnv):
    """Vector entry point of ``curiofly/Hover-v0``; keywords are `HoverConfig` fields."""

    def __init__(self, num_envs: int, **kwargs: Any) -> None:
        super().__init__(num_envs, task="hover", **kwargs)
