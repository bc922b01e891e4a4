"""Rollout storage: time-major (T, N, ...) blocks and typed minibatches."""

from curiofly.storage.rollout import Minibatch, RolloutBuffer, TrainBatch, iterate_minibatches

__all__ = ["Minibatch", "RolloutBuffer", "TrainBatch", "iterate_minibatches"]
