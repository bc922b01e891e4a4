"""Running observation normalisation, as OpenAI Baselines' RunningMeanStd (SPEC §4).

The statistics are kept in float64 (Baselines sums in float64 too), the variance is floored at 1e-2
before the square root, and the normalised observation is clipped to +-5.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

__all__ = ["RunningMeanStd"]


class RunningMeanStd(nn.Module):
    """Mean and variance of a stream of vectors, merged batch by batch (Chan et al.'s parallel form).

    Args:
        shape: shape of one observation, e.g. ``(38,)``.
        clip: bound of the normalised output, applied symmetrically.
        var_floor: lower bound of the variance used to normalise (not of the stored statistic).
        epsilon: initial pseudo-count, so that the first merge is well defined.

    >>> rms = RunningMeanStd((2,))
    >>> rms.update(torch.tensor([[1.0, 10.0], [3.0, 30.0]]))
    >>> [round(v, 2) for v in rms.mean.tolist()]  # a pseudo-count of epsilon starts at 0
    [2.0, 20.0]
    >>> [round(v, 3) for v in rms.normalize(torch.tensor([[2.0, 20.0]]))[0].tolist()]
    [0.0, 0.0]
    """

    mean: Tensor
    var: Tensor
    count: Tensor

    def __init__(
        self, shape: tuple[int, ...], clip: float = 5.0, var_floor: float = 1e-2, epsilon: float = 1e-4
    ) -> None:
        super().__init__()
        if clip <= 0:
            raise ValueError(f"RunningMeanStd clip must be > 0, got {clip!r}")
        if var_floor < 0:
            raise ValueError(f"RunningMeanStd var_floor must be >= 0, got {var_floor!r}")
        self.clip = float(clip)
        self.var_floor = float(var_floor)
        self.register_buffer("mean", torch.zeros(shape, dtype=torch.float64))  # (O,)
        self.register_buffer("var", torch.ones(shape, dtype=torch.float64))  # (O,)
        self.register_buffer("count", torch.tensor(float(epsilon), dtype=torch.float64))  # ()

    @torch.no_grad()
    def update(self, x: Tensor) -> None:
        """Merge a batch ``x`` of shape (..., *shape) into the statistics."""
        x = x.reshape(-1, *self.mean.shape).to(torch.float64)  # (B, O)
        batch_count = x.shape[0]
        if batch_count == 0:
            return
        batch_mean = x.mean(0)
        batch_var = x.var(0, unbiased=False)
        delta = batch_mean - self.mean
        total = self.count + batch_count
        new_mean = self.mean + delta * (batch_count / total)
        m2 = (
            self.var * self.count
            + batch_var * batch_count
            + delta.square() * (self.count * batch_count / total)
        )
        self.mean.copy_(new_mean)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def scale(self) -> tuple[Tensor, Tensor]:
        """(mean, 1 / std) in float32-ready form: std = sqrt(max(var, var_floor))."""
        inv_std = torch.rsqrt(self.var.clamp_min(self.var_floor))
        return self.mean, inv_std

    def normalize(self, x: Tensor) -> Tensor:
        """(x - mean) / sqrt(max(var, floor)), clipped to +-clip, in the dtype of ``x``."""
        mean, inv_std = self.scale()
        out = (x - mean.to(x.dtype)) * inv_std.to(x.dtype)
        return out.clamp_(-self.clip, self.clip)
