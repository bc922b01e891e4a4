"""The training env's obstacle slots in a random order per episode (`NetConfig.obstacle_order` 'shuffle').

The task's observation lists its three obstacles in spawn order, and slot 0 always holds the one on the
spawn-goal line (SPEC §3). A policy trained on that order learns one manoeuvre for slot 0's obstacle and
little from slots 1 and 2 (docs/results.md: it avoids what lies on the line, and its arc then meets the
others as often whether it sees them or not). This wrapper hands the learner each episode's obstacles in
an order drawn at random when that copy resets, so no slot has a role of its own: what the networks
learn about an obstacle in the way has to serve every slot. A permutation of the observation, so no new
information, and the task (spawns, obstacles, dynamics, rewards, success) is untouched.

Only training sees the shuffle: evaluation, the model folder and the exports keep the task's order,
which is one of the six orders the policy trained on.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from curiofly.envs.contract import BatchedEnv, clone_info
from curiofly.envs.observation import MAX_OBSTACLES, OBS_INDEX

__all__ = ["ObstacleShuffle"]

_FIRST = OBS_INDEX["obstacles"].start  # 28: obstacle 0's dx; (dx, dy, dist) per slot
_WIDTH = 3  # entries per obstacle slot


class ObstacleShuffle:
    """``env`` with the obstacle slots (28-36) of every observation it returns in a per-copy random
    order, redrawn whenever that copy starts an episode; the final observation of an ended episode keeps
    that episode's order. Everything else is ``env``'s (attributes and methods are forwarded).

    Args:
        env: the batched task env (`BatchedEnv`).
        seed: the orders' random stream.
    """

    def __init__(self, env: BatchedEnv, seed: int) -> None:
        self.env = env
        self.generator = torch.Generator(device=env.device).manual_seed(seed)
        self.order = self._draw(env.num_envs)  # (N, M) slot i of the learner's obs shows obstacle order[i]
        self._offsets = torch.arange(_WIDTH, device=env.device)  # (3,) within a slot
        self._last_inner: Tensor | None = None  # the env's last obs tensor (to detect reused outputs)

    def __getattr__(self, name: str) -> Any:
        if name == "env":  # (not set yet: copying or unpickling)
            raise AttributeError(name)
        return getattr(self.env, name)

    def _draw(self, n: int) -> Tensor:
        """n random orders of the obstacle slots (n, M), long."""
        keys = torch.rand((n, MAX_OBSTACLES), generator=self.generator, device=self.env.device)
        return keys.argsort(1)

    def _apply(self, obs: Tensor, order: Tensor) -> Tensor:
        """``obs`` (N, O) with its obstacle triplets in ``order`` (N, M): a new tensor."""
        columns = (_FIRST + order.unsqueeze(-1) * _WIDTH + self._offsets).flatten(1)  # (N, 3M)
        out = obs.clone()
        out[:, _FIRST : _FIRST + _WIDTH * MAX_OBSTACLES] = obs.gather(1, columns)
        return out

    def reset(self, seed: int | None = None, **kwargs: Any) -> tuple[Tensor, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, **kwargs)
        self.order = self._draw(self.env.num_envs)
        return self._apply(obs, self.order), info

    def horizon_reset(self) -> Tensor:
        """The env's ground start of every copy (the authors' rollout start), in fresh orders."""
        obs = self.env.horizon_reset()  # type: ignore[attr-defined]
        self.order = self._draw(self.env.num_envs)
        return self._apply(obs, self.order)

    def step(self, actions: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(actions)
        if obs is self._last_inner:  # an env that reuses its output tensors: the trainer keeps references
            reward, terminated, truncated = reward.clone(), terminated.clone(), truncated.clone()
            info = clone_info(info)
        self._last_inner = obs
        final = info.get("final_obs")
        if final is not None:
            info = {**info, "final_obs": self._apply(final, self.order)}  # the ended episodes' own order
        done = (terminated | truncated).unsqueeze(-1)  # (N, 1)
        self.order = torch.where(done, self._draw(self.env.num_envs), self.order)
        return self._apply(obs, self.order), reward, terminated, truncated, info

    def state_dict(self) -> dict[str, Any]:
        """The env's state, the present orders and their random stream."""
        state = getattr(self.env, "state_dict", None)
        return {
            "env": None if state is None else state(),
            "order": self.order.cpu(),
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a `state_dict`; the bare env's state (a run that trained without the shuffle, resumed
        with it) restores the env, and its episodes go on in fresh orders."""
        if "order" not in state:
            self.env.load_state_dict(state)  # type: ignore[attr-defined]
            return
        load = getattr(self.env, "load_state_dict", None)
        if state.get("env") is not None and load is not None:
            load(state["env"])
        self.order = state["order"].to(self.env.device)
        self.generator.set_state(state["generator"])
