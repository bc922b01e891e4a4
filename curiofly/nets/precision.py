"""Which dtype the networks' big matmuls run in: float32, or bfloat16 where the hardware has it.

'auto' picks bfloat16 on a CPU with AMX or AVX512-BF16 (Intel Sapphire Rapids and later, AMD Zen 4 and
later: several times the float32 matmul rate, docs/performance.md) and on a CUDA device that supports
it; float32 elsewhere (a CPU without them emulates bfloat16, slower than float32). Weights, optimiser
state, losses and the gradient clip stay float32 either way (`curiofly.algos.ppo_fused`).
"""

from __future__ import annotations

from typing import Literal

import torch

__all__ = ["MatmulDtype", "bf16_matmul_supported", "resolve_matmul_dtype"]

MatmulDtype = Literal["auto", "float32", "bfloat16"]


def bf16_matmul_supported(device: str | torch.device = "cpu") -> bool:
    """True where bfloat16 matmuls run natively on ``device`` (CPU: AMX tiles or AVX512-BF16)."""
    device = torch.device(device)
    if device.type == "cuda":
        return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())
    if device.type != "cpu":
        return False
    cpu = torch.cpu
    amx = getattr(cpu, "_is_amx_tile_supported", lambda: False)
    avx512_bf16 = getattr(cpu, "_is_avx512_bf16_supported", lambda: False)
    return bool(amx() or avx512_bf16())


def resolve_matmul_dtype(name: MatmulDtype, device: str | torch.device = "cpu") -> torch.dtype:
    """'float32' | 'bfloat16' | 'auto' -> the torch dtype ('auto': `bf16_matmul_supported`).

    >>> resolve_matmul_dtype("float32")
    torch.float32
    """
    if name == "float32":
        return torch.float32
    if name == "bfloat16":
        return torch.bfloat16
    if name == "auto":
        return torch.bfloat16 if bf16_matmul_supported(device) else torch.float32
    raise ValueError(f"matmul dtype must be 'auto', 'float32' or 'bfloat16', got {name!r}")
