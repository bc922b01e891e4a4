"""Rollout storage: one time-major block (T, N, ...) per PPO update, the view of it a curiosity module
reads (`CuriosityBlock`), and typed minibatches over it."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, NamedTuple

import torch
from torch import Tensor

__all__ = [
    "CuriosityBlock",
    "Minibatch",
    "RolloutBuffer",
    "TrainBatch",
    "iterate_minibatches",
    "iterate_packed_minibatches",
    "pack_batch",
]


class CuriosityBlock(NamedTuple):
    """One rollout as a curiosity module sees it; time-major, on the run's device."""

    obs: Tensor  # (T, N, O) raw (unnormalised) observation s_t the action was taken in
    actions: Tensor  # (T, N, A) action a_t as sampled by the policy (before the env's clip)
    next_obs: Tensor  # (T, N, O) raw s_{t+1}; the final observation where the episode ended at t
    rewards: Tensor  # (T, N) extrinsic reward r_ext,t
    terminated: Tensor  # (T, N) bool: episode ended at t by crash or success
    truncated: Tensor  # (T, N) bool: episode ended at t by the time limit


class TrainBatch(NamedTuple):
    """What the PPO update needs, flattened to B = T * N samples."""

    obs: Tensor  # (B, O) normalised observation s_t
    actions: Tensor  # (B, A) sampled action a_t
    logp_old: Tensor  # (B,) log pi_old(a_t | s_t)
    advantages: Tensor  # (B,) policy advantage (standardised by the update, not here)
    returns: Tensor  # (B, H) value target per head
    values_old: Tensor  # (B, H) V(s_t) per head before the update (for explained variance)
    weights: Tensor | None = None  # (B,) importance weights of the advantages after standardising; None: 1


class Minibatch(NamedTuple):
    """One minibatch of a `TrainBatch` (b samples)."""

    obs: Tensor  # (b, O)
    actions: Tensor  # (b, A)
    logp_old: Tensor  # (b,)
    advantages: Tensor  # (b,)
    returns: Tensor  # (b, H)


class RolloutBuffer:
    """Preallocated storage for T steps of N copies, on one device.

    Args:
        num_steps: T, steps per copy per rollout.
        num_envs: N, parallel copies.
        obs_dim: O.
        act_dim: A.
        device: where every tensor lives.
        dtype: floating dtype of observations, actions and rewards.

    >>> buf = RolloutBuffer(4, 2, obs_dim=3, act_dim=1)
    >>> buf.obs.shape, buf.rewards.shape
    (torch.Size([4, 2, 3]), torch.Size([4, 2]))
    """

    def __init__(
        self,
        num_steps: int,
        num_envs: int,
        obs_dim: int,
        act_dim: int,
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float32,
    ) -> None:
        if num_steps < 1 or num_envs < 1:
            raise ValueError(
                f"RolloutBuffer needs num_steps >= 1 and num_envs >= 1, got {num_steps}, {num_envs}"
            )
        t, n = num_steps, num_envs
        kw: dict[str, Any] = {"device": device, "dtype": dtype}
        self.num_steps, self.num_envs = t, n
        self.obs = torch.zeros(t, n, obs_dim, **kw)  # (T, N, O) raw s_t
        self.next_obs = torch.zeros(t, n, obs_dim, **kw)  # (T, N, O) raw s_{t+1}, final obs where done
        self.actions = torch.zeros(t, n, act_dim, **kw)  # (T, N, A) sampled a_t
        self.logp = torch.zeros(t, n, **kw)  # (T, N) log pi_old(a_t | s_t)
        self.rewards = torch.zeros(t, n, **kw)  # (T, N) r_ext,t
        self.terminated = torch.zeros(t, n, dtype=torch.bool, device=device)  # (T, N)
        self.truncated = torch.zeros(t, n, dtype=torch.bool, device=device)  # (T, N)
        self.success = torch.zeros(t, n, dtype=torch.bool, device=device)  # (T, N) ended by success at t

    def rows(self, start: int, stop: int) -> RolloutBuffer:
        """Steps ``start ... stop - 1`` of every copy as a buffer of views (writes go to this one)."""
        view = object.__new__(RolloutBuffer)
        view.num_steps, view.num_envs = stop - start, self.num_envs
        for name in _FIELDS:
            setattr(view, name, getattr(self, name)[start:stop])
        return view

    def move_to_front(self, start: int) -> None:
        """Copy steps ``start ... T - 1`` to ``0 ... T - 1 - start`` (steps held over for the next update)."""
        count = self.num_steps - start
        for name in _FIELDS:
            field = getattr(self, name)
            field[:count] = field[start:].clone()

    def state_dict(self) -> dict[str, Tensor]:
        """Copies of every field (T, N, ...): a checkpoint of the steps these rows hold."""
        return {name: getattr(self, name).clone() for name in _FIELDS}

    def load_rows(self, state: dict[str, Tensor]) -> int:
        """Write a `state_dict` of k rows into steps 0 ... k - 1; returns k."""
        k = int(state["obs"].shape[0])
        if k > self.num_steps or tuple(state["obs"].shape[1:]) != tuple(self.obs.shape[1:]):
            raise ValueError(
                f"{k} checkpointed rollout steps of shape {tuple(state['obs'].shape[1:])} do not fit a "
                f"buffer of {self.num_steps} steps of {tuple(self.obs.shape[1:])}"
            )
        for name in _FIELDS:
            getattr(self, name)[:k] = state[name].to(getattr(self, name).device)
        return k

    @property
    def done(self) -> Tensor:
        """(T, N) bool: an episode ended at step t (either way)."""
        return self.terminated | self.truncated

    def curiosity_block(self) -> CuriosityBlock:
        """The block as a curiosity module sees it (views, not copies: read only)."""
        return CuriosityBlock(
            self.obs, self.actions, self.next_obs, self.rewards, self.terminated, self.truncated
        )


_FIELDS = ("obs", "next_obs", "actions", "logp", "rewards", "terminated", "truncated", "success")


def pack_batch(batch: TrainBatch) -> Tensor:
    """The fields a minibatch needs as one (B, O + A + 2 + H) tensor: obs, actions, logp_old,
    advantages, returns (so that each minibatch is a single gather)."""
    return torch.cat(
        (batch.obs, batch.actions, batch.logp_old[:, None], batch.advantages[:, None], batch.returns), dim=1
    )


def iterate_packed_minibatches(
    packed: Tensor, minibatch_size: int, epochs: int, generator: torch.Generator | None = None
) -> Iterator[Tensor]:
    """Shuffle the rows of ``packed`` (B, F) once per epoch and yield minibatches of rows (b, F) (the last
    one of an epoch may be smaller)."""
    if minibatch_size < 1 or epochs < 1:
        raise ValueError(
            f"iterate_minibatches needs minibatch_size, epochs >= 1, got {minibatch_size}, {epochs}"
        )
    size = packed.shape[0]
    for _ in range(epochs):
        perm = torch.randperm(size, generator=generator, device=packed.device)
        for start in range(0, size, minibatch_size):
            yield packed.index_select(0, perm[start : start + minibatch_size])  # (b, F)


def iterate_minibatches(
    batch: TrainBatch, minibatch_size: int, epochs: int, generator: torch.Generator | None = None
) -> Iterator[Minibatch]:
    """Shuffle ``batch`` once per epoch and yield minibatches (the last one of an epoch may be smaller).

    All fields are packed into one (B, F) tensor up front (`pack_batch`) so that each minibatch is a
    single gather.
    """
    obs_dim, act_dim, heads = batch.obs.shape[1], batch.actions.shape[1], batch.returns.shape[1]
    sizes = [obs_dim, act_dim, 1, 1, heads]
    for rows in iterate_packed_minibatches(pack_batch(batch), minibatch_size, epochs, generator):
        obs, actions, logp, adv, ret = torch.split(rows, sizes, dim=1)
        yield Minibatch(obs, actions, logp[:, 0], adv[:, 0], ret)
