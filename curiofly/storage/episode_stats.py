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
_SKIPPED = ("done", "crash_reason")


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
        as episode/<key>), and reward/<term> for each reward term.
        """
        if self.episode is None or self.done is None or self.terms is None:
            return {}
        assert self.episode_keys is not None and self.term_keys is not None
        episode, done, terms = self.episode[:steps], self.done[:steps], self.terms[:steps]
        valid = done.unsqueeze(-1) & torch.isfinite(episode)  # (T, N, M)
        sums = torch.where(valid, episode, torch.zeros((), device=self.device)).sum((0, 1))  # (M,)
        counts = valid.sum((0, 1))  # (M,)
        term_means = terms.mean((0, 1))  # (R,)
        packed = torch.cat((sums, counts.to(sums.dtype), term_means, done.sum().reshape(1).to(sums.dtype)))
        values = packed.tolist()
        m = len(self.episode_keys)
        out: dict[str, float] = {"episode/count": values[-1]}
        for i, key in enumerate(self.episode_keys):
            c = values[m + i]
            out[EPISODE_METRIC_NAMES.get(key, f"episode/{key}")] = values[i] / c if c > 0 else float("nan")
        for i, key in enumerate(self.term_keys):
            out[f"reward/{key}"] = values[2 * m + i]
        return out
