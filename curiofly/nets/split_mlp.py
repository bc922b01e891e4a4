"""The paper's split-input MLP (SPEC §4, paper §Policy and Value Networks).

The first ``split`` observation entries (odometry and the previous motor command, 28) go through
Linear(28 -> 256) + tanh; its output is concatenated with the remaining entries (obstacles and goal, 10)
and goes through Linear(266 -> 256) + tanh, then a linear output layer. (tanh: `curiofly.nets.tanh`.)
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from curiofly.nets.tanh import tanh

__all__ = ["LOW_PRECISION_MIN_ROWS", "SplitInputMLP", "normc_"]

LOW_PRECISION_MIN_ROWS = 128
"""Batches smaller than this multiply in float32 whatever ``matmul_dtype`` says: at N = 16 (a rollout
step) the casts and oneDNN's per-call cost of a bfloat16 matmul exceed the float32 matmul itself."""


@torch.no_grad()
def normc_(weight: Tensor, std: float, generator: torch.Generator | None = None) -> Tensor:
    """Baselines' ``normc_initializer``: Gaussian rows (one per output unit) rescaled to norm ``std``.

    Baselines stores weights as (in, out) and normalises columns; torch stores (out, in), hence rows.
    """
    w = torch.randn(weight.shape, generator=generator, dtype=torch.float32, device=weight.device)
    w *= std / w.square().sum(dim=1, keepdim=True).sqrt()
    weight.copy_(w.to(weight.dtype))
    return weight


class SplitInputMLP(nn.Module):
    """obs (B, O) -> out (B, out_dim) through the paper's split two-layer tanh MLP.

    Args:
        obs_dim: length of the observation vector O (38).
        split: how many leading entries enter the first layer (28); the rest join at the second.
        hidden: width of both hidden layers (256).
        out_dim: output size (4 action means, or 1 value).
        out_std: norm of each output unit's initial weight row (Baselines: 0.01 policy, 1.0 value).
        generator: random stream for the initial weights.
        matmul_dtype: if given (torch.bfloat16; float32 means None), the second layer -- 90% of the
            FLOPs -- multiplies in this dtype (AMX / tensor cores), accumulating and returning float32;
            weights stay float32. Batches below `LOW_PRECISION_MIN_ROWS` rows stay float32.

    >>> net = SplitInputMLP(38, 28, 256, 4, generator=torch.Generator().manual_seed(0))
    >>> net(torch.zeros(5, 38)).shape
    torch.Size([5, 4])
    """

    def __init__(
        self,
        obs_dim: int = 38,
        split: int = 28,
        hidden: int = 256,
        out_dim: int = 1,
        out_std: float = 1.0,
        generator: torch.Generator | None = None,
        matmul_dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        if not 0 < split <= obs_dim:
            raise ValueError(f"SplitInputMLP split must be in [1, obs_dim={obs_dim}], got {split!r}")
        if hidden < 1 or out_dim < 1:
            raise ValueError(f"SplitInputMLP hidden and out_dim must be >= 1, got {hidden!r}, {out_dim!r}")
        self.split = split
        self.matmul_dtype = None if matmul_dtype == torch.float32 else matmul_dtype
        self.first = nn.Linear(split, hidden)
        self.second = nn.Linear(hidden + obs_dim - split, hidden)
        self.out = nn.Linear(hidden, out_dim)
        for layer, std in ((self.first, 1.0), (self.second, 1.0), (self.out, out_std)):
            normc_(layer.weight, std, generator)
            nn.init.zeros_(layer.bias)

    def forward(self, obs: Tensor) -> Tensor:
        """obs (B, O), already normalised -> (B, out_dim)."""
        head, tail = obs[..., : self.split], obs[..., self.split :]  # (B, 28), (B, 10)
        h = tanh(F.linear(head, self.first.weight, self.first.bias))  # (B, 256)
        z = torch.cat((h, tail), dim=-1)  # (B, 266)
        if self.matmul_dtype is None or obs.shape[0] < LOW_PRECISION_MIN_ROWS:
            h = tanh(F.linear(z, self.second.weight, self.second.bias))  # (B, 256)
        else:  # tanh stays in float32: bfloat16 tanh is slow on CPU
            low = F.linear(z.to(self.matmul_dtype), self.second.weight.to(self.matmul_dtype))
            h = tanh(low.float() + self.second.bias)  # (B, 256)
        return F.linear(h, self.out.weight, self.out.bias)  # (B, out_dim)
