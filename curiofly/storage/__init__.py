"""Rollout storage: time-major (T, N, ...) blocks, typed minibatches and the episode-metrics buffer."""

from curiofly.storage.episode_stats import EpisodeStatsBuffer
from curiofly.storage.rollout import CuriosityBlock, Minibatch, RolloutBuffer, TrainBatch, iterate_minibatches

__all__ = [
    "CuriosityBlock",
    "EpisodeStatsBuffer",
    "Minibatch",
    "RolloutBuffer",
    "TrainBatch",
    "iterate_minibatches",
]
