"""The synchronous half both curiosity modules share: train on a schedule of PPO updates, then report.

A `ScheduledModule` trains when ``ppo_update % config.train_every == 0`` (and its buffer holds data and
``config.train_steps > 0``) with its own `train_now`, and returns one dict of metrics per update: the
last block's, the training's losses (NaN where none ran), the buffer's fill and the seconds per phase.
`curiofly.curiosity.background.BackgroundTraining` calls the same pieces apart (`buffer_entries` /
`store`, `training_due`, `train_now`, `update_metrics`, `buffer_metrics`, `scoring_nets`) to run the
training in a thread instead.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor

from curiofly.curiosity._common import Stopwatch
from curiofly.curiosity.base import CuriosityBlock, CuriosityModule

__all__ = ["ScheduledModule"]

_NAN = float("nan")


class ScheduledModule(CuriosityModule):
    """A `CuriosityModule` that trains itself every ``config.train_every`` PPO updates.

    Subclasses set ``config`` (with ``train_every`` and ``train_steps``), ``buffer`` (with ``len``),
    ``device``, ``nets`` (what `train_now` trains in place), ``scoring_nets`` (what the bonus is computed
    with: ``nets`` itself, or a frozen copy a wrapper puts there), ``updates_trained``, ``train_keys``
    (the names of `train_now`'s losses), ``_clock`` (a `Stopwatch` whose phases are reward, observe and
    train) and ``_block_metrics`` (the last block's statistics).
    """

    config: Any
    buffer: Any
    device: torch.device
    nets: Any  # an nn.Module with the module's own methods (losses, ...)
    scoring_nets: Any
    updates_trained: int
    train_keys: tuple[str, ...]
    _clock: Stopwatch
    _block_metrics: dict[str, float]

    @abstractmethod
    def buffer_entries(self, block: CuriosityBlock) -> tuple[Tensor, ...] | None:
        """``observe`` without the storing: the block's new buffer entries (None: none)."""

    @abstractmethod
    def store(self, entries: tuple[Tensor, ...]) -> None:
        """Add entries from `buffer_entries` to the buffer."""

    @abstractmethod
    def train_now(self) -> dict[str, float]:
        """One scheduled training; returns its mean losses under `train_keys`. It touches only `nets`,
        its optimiser and its generator, and reads the buffer."""

    def lend_caller_core(self, lent: bool) -> None:
        """Told by a wrapper that trains this module on a thread of its own (`BackgroundTraining`): the
        run loop's thread now waits for the training (``lent``), or computes again. A module whose
        training can use a second thread takes it only while lent; by default this does nothing."""

    @abstractmethod
    def buffer_metrics(self, held: Sequence[tuple[Tensor, ...]] = ()) -> dict[str, float]:
        """The buffer's fill, with ``held`` entries (not stored yet) counted as if stored."""

    def observe(self, block: CuriosityBlock) -> None:
        """Add the block's new entries (`buffer_entries`) to the buffer (`store`)."""
        entries = self.buffer_entries(block)
        if entries is not None:
            self.store(entries)

    def update(self, ppo_update: int) -> dict[str, float]:
        """Train if the schedule says so at ``ppo_update``; return this update's metrics."""
        self._clock.start("train")
        train = self.training_due(ppo_update)
        losses = self.train_now() if train else dict.fromkeys(self.train_keys, _NAN)
        self._clock.stop("train")
        return self.update_metrics(losses, train)

    def training_due(self, ppo_update: int) -> bool:
        """The schedule calls for a training at ``ppo_update`` and the buffer holds data to train on."""
        cfg = self.config
        return ppo_update % cfg.train_every == 0 and cfg.train_steps > 0 and len(self.buffer) > 0

    def update_metrics(self, losses: dict[str, float], trained: bool) -> dict[str, float]:
        """Count the update's training (if ``trained``); its metrics, in the order the logs have always
        had: the last block's, ``losses``, ``trained``, the buffer's fill and the seconds per phase since
        the last call."""
        self.updates_trained += int(trained)
        seconds = self._clock.pop()
        metrics = dict(self._block_metrics)
        metrics.update(losses)
        metrics["trained"] = float(trained)
        metrics.update(self.buffer_metrics())
        for phase in ("reward", "observe", "train"):
            metrics[f"time_{phase}_s"] = seconds.get(phase, 0.0)
        metrics["time_s"] = sum(seconds.values())
        return metrics
