"""The two-head control: PPO with the curiosity value head V_C and its optimiser, fed r_int = 0.

PPO+HCM differs from PPO in two ways at once: the bonus, and a second value head whose GAE is added to
the policy's advantage (SPEC §5). This arm keeps the second head and drops the bonus, so a grid can tell
the two apart. TrainConfig has no setting for it (a curiosity module is what gives PPO its second head),
so the grid passes a module whose r_int is always 0 and that never trains (the benchmark's
`ZeroCuriosity`) through `curiofly.train.runner.train`'s ``curiosity`` argument; the run folder's
config.json then reads plain 'ppo', and the grid records the control in its ``grid_cell.json``.
"""

from __future__ import annotations

from typing import Any

from curiofly.bench.train import ZeroCuriosity
from curiofly.curiosity.base import CuriosityModule

__all__ = ["zero_bonus_factory"]


def zero_bonus_factory(env: Any) -> CuriosityModule:
    """A `curiofly.train.trainer.CuriosityFactory`: r_int = 0 for any env."""
    return ZeroCuriosity()
