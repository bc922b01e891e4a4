"""Generalised advantage estimation for one or two value heads (SPEC §5), as pure functions.

Conventions, for a rollout of T steps from N copies, time-major:

- ``next_values[t]`` is V(s_{t+1}), where s_{t+1} is the *final* observation of the episode if it ended
  at step t (so a truncation bootstraps from V(final obs), SB3's treatment) and the rollout's next
  observation at t = T - 1 (so the last step bootstraps too).
- ``terminated[t]`` (crash or success) cuts the bootstrap: delta_t = r_t - V(s_t). The authors' GAE used
  delta = r alone on a success, dropping -V(s_t) (SPEC §10); not by default, but a ``reward_only`` mask
  (``PPOConfig.success_delta='authors'``: the success steps) reproduces it.
- ``terminated[t] | truncated[t]`` cuts the recursion: the next step belongs to a new episode.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

__all__ = ["Advantages", "combined_advantage", "compute_advantages", "gae", "td_errors"]


class Advantages(NamedTuple):
    """Advantages and value targets of one rollout."""

    policy: Tensor  # (T, N) advantage for the policy loss: the sum of the heads' GAE
    per_head: Tensor  # (T, N, H) GAE of each head on its own reward
    returns: Tensor  # (T, N, H) value targets: per_head + values


def _float_mask(mask: Tensor, like: Tensor) -> Tensor:
    """A (T, N) bool mask as 0/1 in ``like``'s dtype, broadcastable against ``like`` (T, N, ...)."""
    m = mask.to(like.dtype)
    return m.reshape(m.shape + (1,) * (like.dim() - m.dim()))


def td_errors(
    rewards: Tensor,
    values: Tensor,
    next_values: Tensor,
    terminated: Tensor,
    gamma: float,
    reward_only: Tensor | None = None,
) -> Tensor:
    """delta_t = r_t + gamma V(s_{t+1}) (1 - terminated_t) - V(s_t); every input (T, N, ...), masks (T, N).

    Where ``reward_only`` (T, N) is set, delta_t = r_t (the authors' success steps)."""
    deltas = rewards + gamma * next_values * (1.0 - _float_mask(terminated, rewards)) - values
    if reward_only is None:
        return deltas
    mask = reward_only.reshape(reward_only.shape + (1,) * (rewards.dim() - reward_only.dim()))
    return torch.where(mask, rewards, deltas)


def gae(
    rewards: Tensor,
    values: Tensor,
    next_values: Tensor,
    terminated: Tensor,
    truncated: Tensor,
    gamma: float,
    lam: float,
    reward_only: Tensor | None = None,
) -> Tensor:
    """GAE(gamma, lambda): A_t = delta_t + gamma lambda (1 - done_t) A_{t+1}, A_T = 0.

    Args:
        rewards: (T, N, ...) reward r_t received for the action at step t.
        values: (T, N, ...) V(s_t).
        next_values: (T, N, ...) V(s_{t+1}); the final observation's value where an episode ended at t.
        terminated: (T, N) bool, episode ended at t by crash or success (no bootstrap).
        truncated: (T, N) bool, episode ended at t by the time limit (bootstrap from next_values).
        gamma: discount.
        lam: GAE lambda.
        reward_only: (T, N) bool or None; where set, delta_t = r_t (only meaningful on terminated steps:
            the authors' GAE on a success). None: the standard delta everywhere.

    Returns:
        Advantages, the shape of ``rewards``.

    >>> r = torch.tensor([[1.0], [1.0]])
    >>> v = torch.zeros(2, 1)
    >>> no = torch.zeros(2, 1, dtype=torch.bool)
    >>> gae(r, v, v, no, no, gamma=0.5, lam=1.0).flatten().tolist()
    [1.5, 1.0]
    """
    if not (rewards.shape == values.shape == next_values.shape):
        raise ValueError(
            f"gae: rewards, values and next_values must share a shape, got {tuple(rewards.shape)}, "
            f"{tuple(values.shape)}, {tuple(next_values.shape)}"
        )
    if terminated.shape != rewards.shape[:2] or truncated.shape != rewards.shape[:2]:
        raise ValueError(f"gae: terminated and truncated must be (T, N) = {tuple(rewards.shape[:2])}")
    if reward_only is not None and reward_only.shape != rewards.shape[:2]:
        raise ValueError(f"gae: reward_only must be (T, N) = {tuple(rewards.shape[:2])}")
    deltas = td_errors(rewards, values, next_values, terminated, gamma, reward_only)  # (T, N, ...)
    decay = (gamma * lam) * (1.0 - _float_mask(terminated | truncated, rewards))  # (T, N, 1...)
    decay = decay.expand_as(deltas)
    advantages = torch.empty_like(deltas)
    running = torch.zeros_like(deltas[0])
    for t in range(deltas.shape[0] - 1, -1, -1):
        running = torch.addcmul(deltas[t], decay[t], running)
        advantages[t] = running
    return advantages


def combined_advantage(
    rewards_ext: Tensor,
    rewards_int: Tensor,
    values: Tensor,
    next_values: Tensor,
    terminated: Tensor,
    truncated: Tensor,
    gamma: float,
    lam: float,
    reward_only: Tensor | None = None,
) -> Tensor:
    """The policy's advantage from the combined TD error (SPEC §5, the paper's eq. 10 corrected).

    delta_t = (r_ext,t + r_int,t) + gamma (V(s_{t+1}) + V_C(s_{t+1})) (1 - terminated_t)
    - (V(s_t) + V_C(s_t)), accumulated by GAE. GAE is linear in (r, V) for fixed masks, so this equals
    the sum of the two heads' advantages, which is what `compute_advantages` returns; this form is the
    reference the tests hold it to (equal up to float rounding).

    Args:
        rewards_ext: (T, N) extrinsic reward.
        rewards_int: (T, N) curiosity reward.
        values: (T, N, 2) V and V_C at s_t.
        next_values: (T, N, 2) V and V_C at s_{t+1} (final observation where an episode ended).
        terminated: (T, N) bool.
        truncated: (T, N) bool.
        gamma: discount.
        lam: GAE lambda.
        reward_only: (T, N) bool or None: steps whose combined delta is r_ext + r_int alone (see `gae`).

    Returns:
        (T, N) advantage.
    """
    if values.shape[-1] != 2 or next_values.shape[-1] != 2:
        raise ValueError(f"combined_advantage: values must be (T, N, 2), got {tuple(values.shape)}")
    rewards, v, v_next = rewards_ext + rewards_int, values.sum(-1), next_values.sum(-1)
    return gae(rewards, v, v_next, terminated, truncated, gamma, lam, reward_only)


def compute_advantages(
    rewards: Tensor,
    values: Tensor,
    next_values: Tensor,
    terminated: Tensor,
    truncated: Tensor,
    gamma: float,
    lam: float,
    reward_only: Tensor | None = None,
) -> Advantages:
    """Per-head GAE, value targets and the policy advantage for one (H = 1) or two (H = 2) heads.

    Args:
        rewards: (T, N, H) reward per head: column 0 r_ext, column 1 (H = 2) r_int.
        values: (T, N, H) V(s_t) per head.
        next_values: (T, N, H) V(s_{t+1}) per head.
        terminated: (T, N) bool; ends both heads' episodes without bootstrap (crash and success).
        truncated: (T, N) bool; ends both heads' episodes with bootstrap.
        gamma: discount.
        lam: GAE lambda.
        reward_only: (T, N) bool or None: steps whose delta is r alone, in every head and in the combined
            advantage (the authors' success steps, ``PPOConfig.success_delta='authors'``).

    Returns:
        `Advantages`; the policy advantage is the sum of the heads' GAE (with H = 2 the paper's combined
        advantage, `combined_advantage`, by linearity).
    """
    if rewards.dim() != 3 or rewards.shape[-1] not in (1, 2):
        raise ValueError(
            f"compute_advantages: rewards must be (T, N, H) with H in (1, 2), got {rewards.shape}"
        )
    per_head = gae(rewards, values, next_values, terminated, truncated, gamma, lam, reward_only)  # (T, N, H)
    return Advantages(policy=per_head.sum(-1), per_head=per_head, returns=per_head + values)
