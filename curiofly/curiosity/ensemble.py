"""Ensembles as one set of stacked weights: K networks of one shape run as batched matmuls.

Every layer here holds its K members' weights in one tensor with a leading K dimension and evaluates all
K in one ``torch.baddbmm``, never a Python loop over members. Inputs are ``(K, B, ...)``: member k sees
row k (the members may see different minibatches).

The two strided layers are the convolutions HCM uses, with kernel size equal to the stride (kernel 2,
stride 2): windows do not overlap, so a convolution is a linear map of each window and a transposed
convolution a linear map of each position. They equal ``nn.Conv1d(c_in, c_out, s, stride=s)`` and
``nn.ConvTranspose1d(c_in, c_out, s, stride=s)`` on sequences whose length is a multiple of s, with the
data laid out time-major, channels last: ``(K, B, L, C)``.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

__all__ = [
    "EnsembleLinear",
    "EnsembleStridedConv1d",
    "EnsembleStridedConvTranspose1d",
    "clip_grad_norm_per_member",
]


def _uniform(shape: tuple[int, ...], bound: float, generator: torch.Generator) -> nn.Parameter:
    """U(-bound, bound) drawn from ``generator`` on the CPU (so a seed gives the same weights anywhere)."""
    data = (torch.rand(shape, generator=generator, dtype=torch.float32) * 2.0 - 1.0) * bound
    return nn.Parameter(data)


class EnsembleLinear(nn.Module):
    """K independent ``nn.Linear(in_features, out_features)`` layers as one batched matmul.

    Initialised like ``nn.Linear`` (weight and bias uniform in ±1/sqrt(in_features)), independently per
    member, from the given generator.

    >>> g = torch.Generator().manual_seed(0)
    >>> layer = EnsembleLinear(3, 4, 2, generator=g)
    >>> layer(torch.zeros(3, 5, 4)).shape
    torch.Size([3, 5, 2])
    """

    def __init__(self, members: int, in_features: int, out_features: int, *, generator: torch.Generator):
        super().__init__()
        bound = 1.0 / math.sqrt(in_features)
        self.weight = _uniform((members, in_features, out_features), bound, generator)  # (K, in, out)
        self.bias = _uniform((members, 1, out_features), bound, generator)  # (K, 1, out)

    def forward(self, *parts: Tensor) -> Tensor:
        """(K, B, in) -> (K, B, out); or several (K, B, in_i) with sum in_i = in, as if concatenated.

        Passing the pieces of a concatenation separately saves materialising it: the pieces meet row
        blocks of the weight, and their products are summed into one output.
        """
        widths = [x.shape[-1] for x in parts]
        if sum(widths) != self.weight.shape[1]:
            raise ValueError(
                f"EnsembleLinear got {sum(widths)} input features, expects {self.weight.shape[1]}"
            )
        if len(parts) == 1:
            return torch.baddbmm(self.bias, parts[0], self.weight)
        out: Tensor = self.bias
        for x, w in zip(parts, self.weight.split(widths, dim=1), strict=True):  # split: no zero-filled grads
            out = torch.baddbmm(out, x, w)
        return out


class EnsembleStridedConv1d(nn.Module):
    """K independent ``nn.Conv1d(c_in, c_out, kernel_size=s, stride=s)``, time-major, channels last.

    The weight of member k is stored as ``(s * c_in, c_out)`` with row ``tap * c_in + channel``, i.e.
    ``conv.weight[o, c, tap] == self.weight[k, tap * c_in + c, o]``.
    """

    def __init__(self, members: int, c_in: int, c_out: int, stride: int, *, generator: torch.Generator):
        super().__init__()
        self.stride = stride
        self.c_in = c_in
        self.linear = EnsembleLinear(members, stride * c_in, c_out, generator=generator)

    def forward(self, x: Tensor) -> Tensor:
        """(K or 1, B, L, C) -> (K, B, L / s, c_out), convolving the first c_in of the C >= c_in channels.

        L must be a multiple of the stride. Extra channels (C > c_in) meet zero weights, so rows that
        carry more numbers per step need no copy. A leading 1 shares the input among all K members (a
        stride-0 batch, without K copies of the input).
        """
        k_in, b, length, c = x.shape
        k, rows, c_out = self.linear.weight.shape
        s = self.stride
        weight = self.linear.weight.view(k, s, self.c_in, c_out)
        if c > self.c_in:  # zero rows for the channels the convolution ignores
            weight = torch.cat([weight, weight.new_zeros(k, s, c - self.c_in, c_out)], 2)
        weight = weight.reshape(k, s * c, c_out)
        windows = x.reshape(k_in, b * (length // s), s * c)  # a view when x is contiguous
        out = torch.baddbmm(self.linear.bias, windows.expand(k, -1, -1), weight)  # stride-0 batch if shared
        return out.reshape(k, b, length // s, c_out)


class EnsembleStridedConvTranspose1d(nn.Module):
    """K independent ``nn.ConvTranspose1d(c_in, c_out, kernel_size=s, stride=s)``, channels last.

    Weight ``(K, c_in, s * c_out)`` with column ``tap * c_out + channel``; one bias per output channel
    shared by the taps, as in ``nn.ConvTranspose1d``: ``deconv.weight[i, c, tap] == weight[k, i, tap *
    c_out + c]``. Initialised like ``nn.ConvTranspose1d`` (bound 1/sqrt(c_out * s)).
    """

    def __init__(self, members: int, c_in: int, c_out: int, stride: int, *, generator: torch.Generator):
        super().__init__()
        self.stride = stride
        self.c_out = c_out
        bound = 1.0 / math.sqrt(c_out * stride)  # PyTorch computes fan_in of a transposed conv this way
        self.weight = _uniform((members, c_in, stride * c_out), bound, generator)  # (K, c_in, s c_out)
        self.bias = _uniform((members, 1, 1, c_out), bound, generator)  # (K, 1, 1, c_out)

    def forward(self, x: Tensor) -> Tensor:
        """(K, B, L, c_in) -> (K, B, L * s, c_out)."""
        k, b, length, c = x.shape
        out = torch.bmm(x.reshape(k, b * length, c), self.weight)  # (K, B L, s c_out)
        return out.reshape(k, b, length * self.stride, self.c_out) + self.bias


def clip_grad_norm_per_member(parameters: list[nn.Parameter], max_norm: float) -> Tensor:
    """Clip each member's gradient to global norm ``max_norm`` over all its parameter slices.

    Every parameter has the member index as its leading dimension. Same rule as
    ``torch.nn.utils.clip_grad_norm_`` (scale by max_norm / (norm + 1e-6) where the norm exceeds it),
    once per member, batched.

    Returns:
        (K,) the members' gradient norms before clipping.
    """
    grads = [p.grad for p in parameters if p.grad is not None]
    if not grads:
        return torch.zeros(0)
    sq = torch.stack([g.pow(2).flatten(1).sum(1) for g in grads]).sum(0)  # (K,)
    norms = sq.sqrt()
    scale = (max_norm / (norms + 1e-6)).clamp(max=1.0)  # (K,)
    for g in grads:
        g.mul_(scale.view(-1, *([1] * (g.dim() - 1))))
    return norms
