"""The training env retries the starts it failed from (`PPOAlgo.retry_failed_starts`).

A trained L2FC policy fails on a fifth of the spawns, and the failures are mostly its own (other
policies solve them; docs/results.md): holes in what it learnt, which on-policy training visits as
rarely as the spawn distribution draws them. This wrapper hands a copy whose episode failed (a crash or
a time-out) the same start again, with probability p, as the episode after the one it has already reset
into (the env's step resets a copy at once): spawn, yaw and obstacle layout, under a new draw of the
motor noise. A retried start that fails again may be retried again, so a start the policy keeps failing
takes a share of the training episodes that grows with p (at most p / (1 - p) retries per fresh start,
in the mean).

The task is untouched: the spawns are the task's own draws, and evaluation, the model folder and the
exports never see the wrapper. Training statistics (success, crash rates in the logs) count the retries
too, so they read lower than the policy's success on fresh spawns; each ended episode's
``info["episode"]["retried"]`` (1 for a retry) gives the logs their share, ``episode/retried``.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from curiofly.envs.contract import BatchedEnv

__all__ = ["FailedStartRetry"]

_KEYS = ("retry_start", "retry_known", "retry_generator", "retry_pending", "retry_current")


class FailedStartRetry:
    """``env`` (a `curiofly.envs.batched.BatchedQuadEnv`) that starts a copy's episode after next from
    its failed episode's start, with probability ``probability``. Everything else is ``env``'s
    (attributes and methods are forwarded).

    Args:
        env: the batched task env; it must have ``episode_starts`` and ``set_next_starts``.
        probability: p in [0, 1): the chance that a failed start is flown again.
        seed: the retries' random stream.

    Raises:
        ValueError: for p outside [0, 1) or an env without the two start methods.
    """

    def __init__(self, env: BatchedEnv, probability: float, seed: int) -> None:
        if not 0.0 <= probability < 1.0:
            raise ValueError(f"retry_failed_starts must be in [0, 1), got {probability}")
        if not (hasattr(env, "episode_starts") and hasattr(env, "set_next_starts")):
            raise ValueError(
                f"retry_failed_starts needs the batched task env (episode_starts, set_next_starts), "
                f"got {type(env).__name__}"
            )
        self.env = env
        self.probability = probability
        self.generator = torch.Generator(device=env.device).manual_seed(seed)
        self._start: Tensor | None = None  # (N, FRESH_DIM) each copy's present episode's start
        flags = torch.zeros(env.num_envs, dtype=torch.bool, device=env.device)
        self._known = flags.clone()
        """Copies whose present start is known (False after a resume from a run without the wrapper)."""
        self._pending = flags.clone()  # the copy's episode after next is a retry
        self._current = flags.clone()  # the copy's present episode is a retry

    def __getattr__(self, name: str) -> Any:
        if name == "env":  # (not set yet: copying or unpickling)
            raise AttributeError(name)
        return getattr(self.env, name)

    def _began_all(self, redrawn: bool) -> None:
        """Every copy began an episode: from its next start (a pending retry), or, where the env
        ``redrawn`` all its starts (a seeded reset), from a fresh one."""
        self._start = self.env.episode_starts()  # type: ignore[attr-defined]
        self._known.fill_(True)
        self._current = torch.zeros_like(self._pending) if redrawn else self._pending
        self._pending = torch.zeros_like(self._pending)

    def reset(self, seed: int | None = None, **kwargs: Any) -> tuple[Tensor, dict[str, Any]]:
        redrawn = seed is not None or self.env.state is None  # type: ignore[attr-defined]  # (the env reseeds its streams)
        obs, info = self.env.reset(seed=seed, **kwargs)
        self._began_all(redrawn)
        return obs, info

    def horizon_reset(self) -> Tensor:
        """The env's ground start of every copy (the authors' rollout start): those are the starts a
        failure there retries."""
        obs = self.env.horizon_reset()  # type: ignore[attr-defined]
        self._began_all(redrawn=False)
        return obs

    def step(self, actions: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(actions)
        done = terminated | truncated
        failed = done & ~info["episode"]["success"].to(torch.bool) & self._known
        draw = torch.rand(done.shape, generator=self.generator, device=done.device)
        retry = failed & (draw < self.probability)
        fresh = self.env.episode_starts()  # type: ignore[attr-defined]  # (read before the write below)
        assert self._start is not None  # (set by every reset, which the env's step requires)
        self.env.set_next_starts(retry, self._start)  # type: ignore[attr-defined]
        self._start = torch.where(done[:, None], fresh, self._start)
        ended_retry = self._current
        self._current = torch.where(done, self._pending, self._current)  # the episode just begun
        self._pending = torch.where(done, retry, self._pending)
        self._known |= done
        info = {**info, "episode": {**info["episode"], "retried": ended_retry.to(reward.dtype)}}
        return obs, reward, terminated, truncated, info

    def state_dict(self) -> dict[str, Any]:
        """The env's state with the present starts, which of them are known, and the random stream."""
        state = dict(self.env.state_dict())  # type: ignore[attr-defined]
        state.update(
            retry_start=None if self._start is None else self._start.clone(),
            retry_known=self._known.clone(),
            retry_generator=self.generator.get_state(),
            retry_pending=self._pending.clone(),
            retry_current=self._current.clone(),
        )
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a `state_dict`. A bare env's state (a run that trained without retries, resumed with
        them) restores the env; its copies retry from their next episode on."""
        self.env.load_state_dict({k: v for k, v in state.items() if k not in _KEYS})  # type: ignore[attr-defined]
        if "retry_known" not in state:
            self._start = None if self.env.state is None else torch.zeros_like(self.env.episode_starts())  # type: ignore[attr-defined]
            for flags in (self._known, self._pending, self._current):
                flags.fill_(False)
            return
        start = state["retry_start"]
        self._start = None if start is None else start.to(self.env.device)
        self._known = state["retry_known"].to(self.env.device)
        self.generator.set_state(state["retry_generator"])
        self._pending = state["retry_pending"].to(self.env.device)
        self._current = state["retry_current"].to(self.env.device)
