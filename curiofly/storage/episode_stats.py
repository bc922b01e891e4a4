"""Per-iteration means of the episode metrics (SPEC §3) and the reward terms, gathered on the device.

`EpisodeStatsBuffer` stores what the env reports per step (its ``info["episode"]`` fields, the
`curiofly.envs.core.EpisodeStats` of each step) for one rollout or metrics window.

Every step's ``info["episode"]`` and ``info["reward_terms"]`` are stacked into (T, N, M) buffers; the
means over finished episodes (and over all steps, for the reward terms) come out in one host sync at
the end of the rollout.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from curiofly.envs.termination import CRASH_NONE, CRASH_REASONS

__all__ = ["EPISODE_METRIC_NAMES", "EpisodeStatsBuffer"]

# env key -> metric name ("failed fly" is the paper's name for a crash)
EPISODE_METRIC_NAMES: dict[str, str] = {
    "return": "episode/return",
    "length": "episode/length",
    "success": "episode/success",
    "crashed": "episode/failed_fly",
    "obstacle_hit": "episode/obstacle_hit",
    "err_x": "episode/err_x",
    "err_y": "episode/err_y",
    "err_z": "episode/err_z",
    "err_roll": "episode/err_roll",
    "err_pitch": "episode/err_pitch",
    "err_yaw": "episode/err_yaw",
    "dist_goal": "episode/dist_goal",
    "dist_obstacles": "episode/dist_obstacles",
}
_SKIPPED = ("done",)
_REASON_KEY = "crash_reason"
"""The env's crash-reason code (`curiofly.envs.termination.CRASH_REASONS`): reported as one rate per
reason, episode/crash_<name>, not as a mean of codes."""


class EpisodeStatsBuffer:
    """Buffers for one rollout of episode metrics and reward terms.

    Args:
        num_steps: T.
        num_envs: N.
        device: the run's device.
    """

    def __init__(self, num_steps: int, num_envs: int, device: str | torch.device = "cpu") -> None:
        self.num_steps, self.num_envs, self.device = num_steps, num_envs, torch.device(device)
        self.episode_keys: list[str] | None = None
        self.term_keys: list[str] | None = None
        self.episode: Tensor | None = None  # (T, N, M) episode metrics, valid where done
        self.done: Tensor | None = None  # (T, N) bool, an episode ended at t
        self.terms: Tensor | None = None  # (T, N, R) reward terms per step

    def _allocate(self, info: dict[str, Any]) -> None:
        episode = info.get("episode", {})
        self.episode_keys = [k for k in episode if k not in _SKIPPED]
        self.term_keys = list(info.get("reward_terms", {}))
        t, n = self.num_steps, self.num_envs
        self.episode = torch.zeros(t, n, len(self.episode_keys), device=self.device)
        self.done = torch.zeros(t, n, dtype=torch.bool, device=self.device)
        self.terms = torch.zeros(t, n, len(self.term_keys), device=self.device)

    def record(self, t: int, info: dict[str, Any], done: Tensor) -> None:
        """Store step ``t`` of ``info`` (the env's step info) and the (N,) ``done`` mask."""
        if self.episode_keys is None:
            self._allocate(info)
        assert self.episode is not None and self.done is not None and self.terms is not None
        if self.episode_keys:
            episode = info["episode"]
            torch.stack(
                [episode[k].to(self.episode.dtype) for k in self.episode_keys], -1, out=self.episode[t]
            )
        if self.term_keys:
            terms = info["reward_terms"]
            torch.stack([terms[k].to(self.terms.dtype) for k in self.term_keys], -1, out=self.terms[t])
        self.done[t].copy_(info["episode"]["done"] if "done" in info.get("episode", {}) else done)

    def summarize(self, steps: int | None = None) -> dict[str, float]:
        """Means over the episodes that ended in the first ``steps`` recorded steps (default: all T; NaN
        where none did) and over those steps.

        Keys: episode/count, the `EPISODE_METRIC_NAMES` values present in the env's info (unknown keys
        as episode/<key>), episode/crash_<reason> (the fraction of the ended episodes that crashed for
        each reason, where the env reports a ``crash_reason``), and reward/<term> for each reward term.
        """
        if self.episode is None or self.done is None or self.terms is None:
            return {}
        assert self.episode_keys is not None and self.term_keys is not None
        episode, done, terms = self.episode[:steps], self.done[:steps], self.terms[:steps]
        valid = done.unsqueeze(-1) & torch.isfinite(episode)  # (T, N, M)
        sums = torch.where(valid, episode, torch.zeros((), device=self.device)).sum((0, 1))  # (M,)
        counts = valid.sum((0, 1))  # (M,)
        term_means = terms.mean((0, 1))  # (R,)
        reasons = [code for code in CRASH_REASONS if code != CRASH_NONE]
        if _REASON_KEY in self.episode_keys:
            code = episode[..., self.episode_keys.index(_REASON_KEY)]  # (T, N)
            codes = torch.tensor(reasons, dtype=code.dtype, device=self.device)
            per_reason = ((code.unsqueeze(-1) == codes) & done.unsqueeze(-1)).sum((0, 1)).to(sums.dtype)
        else:
            per_reason = sums[:0]
        packed = torch.cat(
            (sums, counts.to(sums.dtype), term_means, per_reason, done.sum().reshape(1).to(sums.dtype))
        )
        values = packed.tolist()
        m, r = len(self.episode_keys), len(self.term_keys)
        ended = values[-1]
        out: dict[str, float] = {"episode/count": ended}
        for i, key in enumerate(self.episode_keys):
            if key == _REASON_KEY:
                continue
            c = values[m + i]
            out[EPISODE_METRIC_NAMES.get(key, f"episode/{key}")] = values[i] / c if c > 0 else float("nan")
        for i, key in enumerate(self.term_keys):
            out[f"reward/{key}"] = values[2 * m + i]
        for i in range(len(per_reason)):
            rate = values[2 * m + r + i] / ended if ended > 0 else float("nan")
            out[f"episode/crash_{CRASH_REASONS[reasons[i]]}"] = rate
        return out
