"""The one small interface between the run loop and a curiosity module (ICM, HCM).

The run loop calls, once per rollout and in this order: `intrinsic_reward(block)` for the (T, N) block
of new steps (a `curiofly.storage.rollout.CuriosityBlock`), `observe(block)` to add the block's
experience to the module's buffer, and `update(ppo_update)`, which trains on the module's own schedule
with its own optimiser(s) and returns metrics to log.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

from torch import Tensor

from curiofly.storage.rollout import CuriosityBlock

__all__ = ["CuriosityBlock", "CuriosityModule"]


class CuriosityModule(ABC):
    """A source of intrinsic reward r_int that trains itself on its own schedule."""

    trains_on_a_thread = False
    """True where the module's training runs on a thread of its own (another core's work)."""

    @property
    def lookahead(self) -> int:
        """L: steps after step t that the module must see before r_int,t is complete (0: at once).

        With L > 0 the run loop holds each rollout's last L steps over to the next update, so that PPO
        trains only on steps whose r_int is complete (HCM: 2n - 2).
        """
        return 0

    @abstractmethod
    def intrinsic_reward(self, block: CuriosityBlock) -> Tensor:
        """r_int (T, N) for the T steps that end `lookahead` steps before the block's end.

        Blocks arrive in order and do not overlap. With L = 0 these are the block's own steps; with
        L > 0 the previous block's last L steps and the block's first T - L (zeros for steps before the
        first block). It neither stores the block nor trains on it (a module may first complete a
        training it has in flight, as `curiofly.curiosity.background.BackgroundTraining` does).
        """

    @abstractmethod
    def observe(self, block: CuriosityBlock) -> None:
        """Add the block's experience (transitions or segments) to the module's buffer."""

    @abstractmethod
    def update(self, ppo_update: int) -> dict[str, float]:
        """Train if the schedule says so at PPO update number ``ppo_update`` (0-based); return metrics."""

    def wait(self) -> None:
        """Block until training started in the background (if the module does that) has finished."""
        return None

    @abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """Networks, optimisers, buffer contents and position, counters: everything to resume."""

    @abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what `state_dict` returned."""
