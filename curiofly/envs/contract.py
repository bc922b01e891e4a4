"""The batched task env contract: what the run loop and the algorithms rely on of ``make_env``'s env."""

from __future__ import annotations

from typing import Any, Protocol

import torch
from torch import Tensor

__all__ = ["BatchedEnv", "clone_info", "env_state", "load_env_state"]


class BatchedEnv(Protocol):
    """N copies of a task stepped as one batch on one torch device (``curiofly.envs.make_env``).

    ``step`` returns obs (N, O), reward (N,), terminated (N,), truncated (N,) and an info dict with
    ``final_obs`` (N, O), ``episode`` and ``reward_terms``; a copy whose episode ended is already reset.
    """

    num_envs: int
    obs_dim: int
    act_dim: int
    device: torch.device
    dtype: torch.dtype

    def reset(self, seed: int | None = None) -> tuple[Tensor, dict[str, Any]]: ...

    def step(self, actions: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, dict[str, Any]]: ...


def env_state(env: BatchedEnv) -> dict[str, Any] | None:
    """The env's checkpoint (its ``state_dict``), or None for an env without one."""
    get = getattr(env, "state_dict", None)
    return None if get is None else get()


def load_env_state(env: BatchedEnv, state: dict[str, Any] | None) -> bool:
    """Restore an `env_state` into ``env``; False (nothing done) if there is none or the env has no
    ``load_state_dict``: the caller then starts fresh episodes."""
    load = getattr(env, "load_state_dict", None)
    if state is None or load is None:
        return False
    load(state)
    return True


def clone_info(info: dict[str, Any]) -> dict[str, Any]:
    """A copy of a step's info dict with every tensor cloned (nested dicts too), for an env that
    reuses its output tensors from step to step."""
    return {k: clone_info(v) if isinstance(v, dict) else v.clone() if isinstance(v, Tensor) else v
            for k, v in info.items()}  # fmt: skip
