"""Observations from real episodes, the inputs every export is verified on.

The policy flies the batched env of its evaluation (`curiofly.train.evaluate.build_eval_env`, the
evaluation's seed: episodes unseen in training) and every ``stride``-th step's observations of all
copies are kept, so the set covers spawns on the ground and in the air, take-offs, obstacle passes,
the goal region and (after auto-resets) fresh spawns, rather than the first second of many flights.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from curiofly.train.evaluate import build_eval_env, eval_seed

__all__ = ["episode_observations"]


@torch.no_grad()
def episode_observations(
    policy: torch.nn.Module,
    cfg: Any,
    count: int = 10_000,
    num_envs: int = 50,
    stride: int = 3,
    seed: int = -1,
) -> np.ndarray:
    """``count`` raw observations (count, O) float32 met by ``policy`` flying ``cfg``'s task.

    Args:
        policy: raw obs (N, O) -> actions (N, A).
        cfg: the run's `TrainConfig`.
        count: observations to return.
        num_envs: parallel copies.
        stride: keep every ``stride``-th step (longer flights for the same count).
        seed: env seed; -1: the evaluation's (`eval_seed`).
    """
    if count < 1 or num_envs < 1 or stride < 1:
        raise ValueError(f"count, num_envs and stride must be >= 1, got {count}, {num_envs}, {stride}")
    num_envs = min(num_envs, count)
    seed = eval_seed(cfg, seed)
    env = build_eval_env(cfg, num_envs, seed)
    obs, _ = env.reset(seed=seed)
    kept = [obs.cpu().numpy()]
    have, step = num_envs, 0
    while have < count:
        obs, *_ = env.step(policy(obs))
        step += 1
        if step % stride == 0:
            kept.append(obs.cpu().numpy())
            have += num_envs
    return np.concatenate(kept)[:count].astype(np.float32)
