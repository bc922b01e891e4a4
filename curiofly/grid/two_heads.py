"""The two-head control: PPO with the curiosity value head V_C and its optimiser, fed r_int = 0.

PPO+HCM differs from PPO in two ways at once: the bonus, and a second value head whose GAE is added to
the policy's advantage (SPEC §5). This arm keeps the second head and drops the bonus, so a grid can tell
the two apart. TrainConfig has no setting for it (a curiosity module is what gives PPO its second head),
so the grid passes this module through `curiofly.train.runner.train`'s ``curiosity`` argument; the run
folder's config.json then reads plain 'ppo', and the grid records the control in its ``grid_cell.json``.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from curiofly.curiosity.base import CuriosityBlock, CuriosityModule

__all__ = ["ZeroBonus", "zero_bonus_factory"]


class ZeroBonus(CuriosityModule):
    """A curiosity module whose intrinsic reward is always 0 and that never trains.

    >>> import torch
    >>> from curiofly.storage.rollout import CuriosityBlock
    >>> z = torch.zeros(3, 2)
    >>> block = CuriosityBlock(z[..., None], z[..., None], z[..., None], z, z.bool(), z.bool())
    >>> ZeroBonus().intrinsic_reward(block).shape
    torch.Size([3, 2])
    """

    def intrinsic_reward(self, block: CuriosityBlock) -> Tensor:
        return torch.zeros_like(block.rewards)  # (T, N)

    def observe(self, block: CuriosityBlock) -> None:
        return None

    def update(self, ppo_update: int) -> dict[str, float]:
        return {}

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        return None


def zero_bonus_factory(env: Any) -> CuriosityModule:
    """A `curiofly.train.trainer.CuriosityFactory`: the same `ZeroBonus` for any env."""
    return ZeroBonus()
