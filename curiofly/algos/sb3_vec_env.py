"""A Stable-Baselines3 `VecEnv` over curiofly's batched torch env: numpy at the edge, same-step autoreset.

SB3's algorithms (here: the SAC baseline, SPEC §8) drive a ``stable_baselines3.common.vec_env.VecEnv``.
`SB3VecEnv` wraps the batched env of ``curiofly.envs.make_env`` (N copies stepped as one batch on one
torch device) and converts at the edge only: actions (N, 4) come in as numpy, observations (N, 38),
rewards (N,) and dones (N,) go out as numpy. A copy whose episode ended is reset inside the same step
(SB3's VecEnv convention); its last observation is in ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"]`` is True when the time limit (not a crash or success) ended it, so
SB3's replay buffer bootstraps truncations and not terminations (SPEC §3).

While a metrics window is open (`start_window`), every step's ``info["episode"]`` and
``info["reward_terms"]`` are stacked on the device by `EpisodeStatsBuffer` (as PPO's rollout does), so that
`summarize_window` returns exactly the per-iteration episode metrics a PPO run logs.

>>> from curiofly.envs import make_env
>>> venv = SB3VecEnv(make_env("hover", num_envs=2, compile=False))
>>> venv.seed(0)
[0, 1]
>>> venv.reset().shape
(2, 38)
>>> obs, rewards, dones, infos = venv.step(np.zeros((2, 4), dtype=np.float32))
>>> obs.shape, rewards.shape, dones.shape, len(infos)
((2, 38), (2,), (2,), 2)
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from curiofly.envs.contract import BatchedEnv
from curiofly.envs.gym_env import action_space, observation_space
from curiofly.storage.episode_stats import EpisodeStatsBuffer

__all__ = ["SB3VecEnv"]


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().cpu().numpy()


class SB3VecEnv(VecEnv):
    """N copies of a curiofly task as an SB3 `VecEnv`.

    Args:
        env: a batched env (the `curiofly.envs.contract.BatchedEnv` contract, e.g. ``make_env(...)``).

    Attributes:
        env: the wrapped batched env (its ``visitation`` grid keeps counting every step).
        env_time_s: wall time spent inside the batched env's ``step``, including the numpy conversion.
    """

    def __init__(self, env: BatchedEnv) -> None:
        self.env = env
        self.render_mode = None
        self.env_time_s = 0.0
        self._actions: torch.Tensor | None = None  # (N, A) pending actions of step_async
        self._stats: EpisodeStatsBuffer | None = None
        self._t = 0  # steps recorded in the open window
        self._reward_sum = torch.zeros((), dtype=torch.float64, device=env.device)
        super().__init__(env.num_envs, observation_space(), action_space())

    # ------------------------------------------------------------------------------------ VecEnv API
    def reset(self) -> np.ndarray:
        """Start fresh episodes in every copy: obs (N, 38) float32.

        A seed given by `seed` (SB3 calls it with the algorithm's seed) is used once, by this reset;
        without one the env's random streams continue.
        """
        seed = self._seeds[0]
        obs, _ = self.env.reset(seed=seed)
        self._reset_seeds()
        return _np(obs).astype(np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions (N, 4) for `step_wait`."""
        a = torch.as_tensor(np.asarray(actions, dtype=np.float32))
        if tuple(a.shape) != (self.num_envs, self.env.act_dim):
            raise ValueError(
                f"actions must have shape ({self.num_envs}, {self.env.act_dim}), got {tuple(a.shape)}"
            )
        self._actions = a.to(self.env.device)

    def step_wait(self) -> VecEnvStepReturn:
        """Step every copy: obs (N, 38) float32, rewards (N,) float32, dones (N,) bool, infos (N dicts).

        ``infos[i]`` is empty unless copy i's episode ended; then it holds ``terminal_observation``
        (38,), ``TimeLimit.truncated``, ``is_success`` and a Monitor-style ``episode`` {"r", "l"}.
        """
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async(): call step(actions)")
        t0 = time.perf_counter()
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        self._actions = None
        done = terminated | truncated  # (N,)
        if self._stats is not None:
            if self._t >= self._stats.num_steps:
                raise RuntimeError(
                    f"metrics window of {self._stats.num_steps} steps overran: call summarize_window()"
                )
            self._stats.record(self._t, info, done)
            self._reward_sum += reward.sum(dtype=torch.float64)
            self._t += 1
        dones = _np(done)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            final = _np(info["final_obs"]).astype(np.float32)  # (N, 38)
            trunc = _np(truncated & ~terminated)
            ep = info["episode"]
            ret, length, success = _np(ep["return"]), _np(ep["length"]), _np(ep["success"])
            for i in np.flatnonzero(dones).tolist():
                infos[i] = {
                    "terminal_observation": final[i],
                    "TimeLimit.truncated": bool(trunc[i]),
                    "is_success": bool(success[i]),
                    "episode": {"r": float(ret[i]), "l": int(length[i])},
                }
        out = _np(obs).astype(np.float32), _np(reward).astype(np.float32), dones, infos
        self.env_time_s += time.perf_counter() - t0
        return out

    def close(self) -> None:
        """Nothing to release (the batched env holds only tensors)."""

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The batched env's attribute (shared by every copy), once per index."""
        value = self.render_mode if attr_name == "render_mode" else getattr(self.env, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the batched env (shared by every copy, so ``indices`` must be all)."""
        if len(list(self._get_indices(indices))) != self.num_envs:
            raise ValueError("set_attr: the copies share one batched env; set an attribute for all of them")
        setattr(self.env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method of the batched env once; its result is repeated per index."""
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """No Gymnasium wrappers: False per index."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """No rendering through SB3: None per copy."""
        return [None for _ in range(self.num_envs)]

    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        return [indices] if isinstance(indices, int) else indices

    # ------------------------------------------------------------------------------- metrics window
    def start_window(self, steps_per_copy: int) -> None:
        """Open a metrics window of ``steps_per_copy`` steps of every copy (N * steps_per_copy env steps)."""
        if steps_per_copy < 1:
            raise ValueError(f"start_window: steps_per_copy must be >= 1, got {steps_per_copy}")
        self._stats = EpisodeStatsBuffer(steps_per_copy, self.num_envs, self.env.device)
        self._t = 0
        self._reward_sum.zero_()

    def summarize_window(self, partial: bool = False) -> dict[str, float]:
        """Close the open window: the PPO runner's episode and reward means over it (SPEC §3), or with
        ``partial`` over the steps recorded so far (a window cut short by a wall-clock budget).

        Keys: episode/count, episode/<metric> (NaN where no episode ended), reward/<term>, reward/ext.

        Raises:
            RuntimeError: if no window is open, it is not full yet (without ``partial``), or it is empty.
        """
        stats = self._stats
        if stats is None or self._t == 0 or (self._t != stats.num_steps and not partial):
            filled = 0 if stats is None else f"{self._t} of {stats.num_steps}"
            raise RuntimeError(f"summarize_window: the window is not full ({filled} steps recorded)")
        out = stats.summarize(self._t)
        out["reward/ext"] = float(self._reward_sum) / (self._t * self.num_envs)
        self._stats, self._t = None, 0
        return out

    @property
    def visitation(self) -> torch.Tensor | None:
        """The batched env's (C, C) XY visitation counts, or None if it keeps none."""
        return getattr(self.env, "visitation", None)

    def reset_visitation(self) -> None:
        """Zero the batched env's visitation grid (if it has one)."""
        reset = getattr(self.env, "reset_visitation", None)
        if reset is not None:
            reset()
