"""tanh for the networks' hidden layers, as 2 sigmoid(2x) - 1.

torch 2.13's CPU ``tanh`` on float32 is not vectorised on the Zen 5 EPYC where it was measured (it
runs at about the speed of torch's scalar fallback, with or without AVX-512), while its ``sigmoid`` is:
the identity tanh(x) = 2 sigmoid(2x) - 1 then costs one sigmoid and three cheap passes, several times
less than ``tanh`` itself (figures: docs/performance.md). Its absolute error is a few float32 ulps of 1
(``tanh``'s own: under one), far inside what the networks' bfloat16 matmuls and float32 accumulation
add; relative to a value near 0 it is large (the 1 - 1 cancellation), which a hidden unit, read only
through a matmul, does not see.

Traced exports (ONNX, TorchScript) keep ``torch.tanh``: one standard operator, and every runtime has its
own fast tanh. Both forms are differentiable; the fused PPO update's backward uses 1 - h^2 with either.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["SIGMOID_FORM_MIN_NUMEL", "tanh", "tanh_"]

SIGMOID_FORM_MIN_NUMEL = 8192
"""Tensors from this many elements on take the sigmoid form; smaller ones (a rollout step's (16, 256)
hidden layer) ``torch.tanh``, where the form's three extra operator calls cost more than they save."""


def tanh(x: Tensor) -> Tensor:
    """tanh(x): as 2 sigmoid(2x) - 1 from `SIGMOID_FORM_MIN_NUMEL` elements on (module docstring), else,
    and while tracing an export, ``torch.tanh``.

    >>> tanh(torch.tensor([-30.0, 0.0, 0.5, 30.0])).tolist()
    [-1.0, 0.0, 0.46211716532707214, 1.0]
    >>> tanh(torch.full((8192,), 0.5))[0].item()
    0.46211719512939453
    """
    if x.numel() < SIGMOID_FORM_MIN_NUMEL or torch.jit.is_tracing() or torch.onnx.is_in_onnx_export():
        return torch.tanh(x)
    return torch.sigmoid(x * 2.0).mul(2.0).sub(1.0)


def tanh_(x: Tensor, min_numel: int = SIGMOID_FORM_MIN_NUMEL) -> Tensor:
    """In place: ``x`` becomes tanh(x) (as `tanh`), for tensors that no autograd graph records.

    >>> x = torch.tensor([-30.0, 0.0, 30.0])
    >>> tanh_(x) is x, x.tolist()
    (True, [-1.0, 0.0, 1.0])
    """
    if x.numel() < min_numel:  # (the bound an argument: TorchScript, `ppo_fused`, reads no globals)
        return x.tanh_()
    return x.mul_(2.0).sigmoid_().mul_(2.0).sub_(1.0)
