"""A curiosity module's scheduled training, moved into a background thread (HCMConfig.background_training).

`BackgroundTraining(inner, mode)` is itself a `CuriosityModule`. It runs the inner module's trainings
(`train_now`) in a `TrainingThread` that `update` starts, and delegates everything else. Two modes:

- 'exact': every call first waits for the training in flight, so every number equals the inner module
  alone; the training overlaps PPO's update and the next rollout only.
- 'overlap': the training started at update u has until the bonus of the block ``train_every`` blocks
  later. The blocks in between are scored with a frozen copy of the networks from before it (the inner
  module's `scoring_nets`), and their buffer entries are held back and stored when it ends, so the
  training reads the same data as it would synchronously.

The train_* metrics of a training are released on a fixed schedule: with the next update ('exact') or
with the update that starts the next training ('overlap'), together with ``background_train_s``, its
wall time. Held entries count as stored in the buffer metrics. So neither a checkpoint (which waits for
the training in flight) nor the training's speed changes a logged number. The checkpoint state is the
inner module's plus the scoring copy, the schedule position and the unreleased metrics.

The inner module is a `curiofly.curiosity.scheduled.ScheduledModule` (HCM and ICM are), whose hooks the
wrapper calls apart: `buffer_entries` / `store` (``observe`` in two halves), `training_due`, `train_now`,
`update_metrics`, `buffer_metrics`, and `scoring_nets` / `nets`.

>>> import torch
>>> from curiofly.curiosity.base import CuriosityBlock
>>> from curiofly.curiosity.config import ICMConfig
>>> from curiofly.curiosity.icm import ICM
>>> icm = ICM(ICMConfig(batch_size=8, train_steps=1), obs_dim=38, act_dim=4, num_envs=2, device="cpu",
...           seed=0)
>>> module = BackgroundTraining(icm, "exact")
>>> block = CuriosityBlock(torch.rand(5, 2, 38), torch.rand(5, 2, 4), torch.rand(5, 2, 38),
...                        torch.rand(5, 2), torch.zeros(5, 2, dtype=torch.bool),
...                        torch.zeros(5, 2, dtype=torch.bool))
>>> module.intrinsic_reward(block).shape
torch.Size([5, 2])
>>> module.observe(block); module.update(0)["trained"]  # the training now runs in the background
1.0
>>> module.wait(); module.updates_trained  # attributes other than the interface's: the inner module's
1
"""

from __future__ import annotations

import copy
from typing import Any, Literal

from torch import Tensor

from curiofly.curiosity._common import Stopwatch
from curiofly.curiosity.base import CuriosityBlock, CuriosityModule
from curiofly.curiosity.scheduled import ScheduledModule
from curiofly.curiosity.training_thread import TrainingThread

__all__ = ["BackgroundTraining"]

_NAN = float("nan")
_STATE_KEYS = ("scoring_nets", "scoring_stale", "lag", "finished")
"""What BackgroundTraining adds to the inner module's checkpoint state (HCM's names before the split,
so that older HCM checkpoints load)."""


class BackgroundTraining(CuriosityModule):
    """``inner``'s trainings in a background thread, in ``mode`` 'exact' or 'overlap' (module doc).

    Attributes that are not the `CuriosityModule` interface's (``config``, ``buffer``, ``nets``,
    ``updates_trained``, ...) are read from ``inner``.
    """

    trains_on_a_thread = True

    def __init__(self, inner: ScheduledModule, mode: Literal["exact", "overlap"]):
        if mode not in ("exact", "overlap"):
            raise ValueError(f"BackgroundTraining mode must be 'exact' or 'overlap', got {mode!r}")
        self.inner = inner
        self.mode = mode
        self.overlap = mode == "overlap"
        if self.overlap:  # the copy scores while the thread trains inner.nets in place
            inner.scoring_nets = copy.deepcopy(inner.nets).requires_grad_(False)
        self._scoring_stale = False  # inner.nets hold a training the scoring copy does not have yet
        self._lag = 0  # blocks still to score with the scoring copy before the training must be joined
        self._held: list[tuple[Tensor, ...]] = []  # buffer entries held back while a training runs
        self._keys = (*inner.train_keys, "background_train_s")
        self._finished = dict.fromkeys(self._keys, _NAN)  # the last joined training's metrics, unreleased
        self._clock = Stopwatch(inner.device)
        inner.lend_caller_core(False)  # the run loop's thread computes, except while it waits in _join
        self._worker = TrainingThread(f"{type(inner).__name__.lower()}-training", inner.device)

    def __getattr__(self, name: str) -> Any:
        inner = self.__dict__.get("inner")  # absent while unpickling or copying: no recursion
        if inner is None:
            raise AttributeError(name)
        return getattr(inner, name)

    @property
    def lookahead(self) -> int:
        return self.inner.lookahead

    def _join(self) -> None:
        """Wait for the training in flight (if any), re-raise its error, store the held-back entries."""
        if not self._worker.running:
            return
        self._clock.start("wait")
        self.inner.lend_caller_core(True)  # the training may use this thread's core while it waits
        try:
            self._finished = self._worker.join()
        finally:  # also after a failed training: the buffer stays complete
            self.inner.lend_caller_core(False)
            self._clock.stop("wait")
            held, self._held = self._held, []  # swapped first: an interrupt cannot store twice
            for entries in held:
                self.inner.store(entries)

    def _refresh_scoring_nets(self) -> None:
        """'overlap': the joined training's networks become the ones that score."""
        if self._scoring_stale:
            self.inner.scoring_nets.load_state_dict(self.inner.nets.state_dict())  # parameters and buffers
            self._scoring_stale = False

    def wait(self) -> None:
        """Wait for the training in flight (its train_* metrics still arrive on schedule)."""
        self._join()

    def intrinsic_reward(self, block: CuriosityBlock) -> Tensor:
        """The inner module's r_int, once the training whose networks are due for this block is joined."""
        if not self.overlap:
            self._join()
        elif self._lag == 0:  # the running training's results are due from this block on
            self._join()
            self._refresh_scoring_nets()
        return self.inner.intrinsic_reward(block)

    def observe(self, block: CuriosityBlock) -> None:
        """The inner module's observe; while a training reads the buffer, the entries are held back."""
        if not self.overlap:
            self._join()
        entries = self.inner.buffer_entries(block)
        if entries is not None:
            if self._worker.running:
                self._held.append(entries)
            else:
                self.inner.store(entries)
        self._lag = max(0, self._lag - 1)

    def update(self, ppo_update: int) -> dict[str, float]:
        """Start the training due at ``ppo_update`` (if any) in the background; return the metrics, with
        the train_* ones of the training released now (NaN if none)."""
        if not self.overlap:
            self._join()
        # With a training in flight the buffer is not empty, so this is the same before the join.
        train = self.inner.training_due(ppo_update)
        if train and self.overlap:
            self._join()  # normally joined already, by the bonus of this block
            self._refresh_scoring_nets()
        self._clock.start("train")
        losses = dict.fromkeys(self._keys, _NAN)
        if train or not self.overlap:
            losses, self._finished = self._finished, losses
        if train:
            self._scoring_stale = self.overlap  # set before the start: an interrupt saves them right
            self._lag = self.inner.config.train_every - 1 if self.overlap else 0
            self._worker.start(self.inner.train_now)
        self._clock.stop("train")
        metrics = self.inner.update_metrics(losses, train)
        metrics.update(self.inner.buffer_metrics(self._held))  # held entries count: as after a checkpoint
        seconds = self._clock.pop()
        total = metrics.pop("time_s") + sum(seconds.values())
        metrics["time_train_s"] += seconds.get("train", 0.0)
        metrics["time_wait_s"] = seconds.get("wait", 0.0)
        metrics["time_s"] = total
        return metrics

    def state_dict(self) -> dict[str, Any]:
        """The inner module's state, the scoring copy and the schedule; waits for a training in flight
        (that does not change what the run computes afterwards)."""
        self._join()
        state = self.inner.state_dict()
        clash = set(_STATE_KEYS) & set(state)
        if clash:
            raise ValueError(f"the inner module's state has BackgroundTraining's own keys {sorted(clash)}")
        state.update(
            {
                "scoring_nets": self.inner.scoring_nets.state_dict() if self.overlap else None,
                "scoring_stale": self._scoring_stale,
                "lag": self._lag,
                "finished": dict(self._finished),
            }
        )
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what `state_dict` returned; a state saved in another mode (or by the inner module
        alone) scores with its trained networks."""
        self._join()
        self.inner.load_state_dict(state)
        if self.overlap:
            self.inner.scoring_nets.load_state_dict(state.get("scoring_nets") or self.inner.nets.state_dict())
        self._scoring_stale = bool(state.get("scoring_stale", False)) and self.overlap
        self._lag = int(state.get("lag", 0)) if self.overlap else 0
        self._finished = dict(state.get("finished") or dict.fromkeys(self._keys, _NAN))
