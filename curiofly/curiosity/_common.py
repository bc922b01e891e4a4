"""Small helpers shared by ICM and HCM: matmul precision, wall-clock accounting, seeding."""

from __future__ import annotations

import time
from contextlib import AbstractContextManager
from typing import Any

import torch

from curiofly.nets.precision import bf16_matmul_supported

__all__ = [
    "Stopwatch",
    "autocast",
    "cpu_has_native_bf16",
    "derived_generator",
    "fused_adam_supported",
    "resolve_compute_dtype",
]


def fused_adam_supported(device: torch.device) -> bool:
    """Adam's fused kernel (one pass over all parameters) exists for CPU and CUDA tensors."""
    return device.type in ("cpu", "cuda")


def cpu_has_native_bf16() -> bool:
    """Whether this CPU multiplies bfloat16 in hardware (AMX-BF16 or AVX512-BF16); the same test as the
    PPO networks' 'auto' matmul dtype (`curiofly.nets.precision`)."""
    return bf16_matmul_supported("cpu")


def resolve_compute_dtype(setting: str, device: torch.device) -> str:
    """'auto' -> 'bfloat16' on a CPU with native bfloat16 matmuls, else 'float32'; others unchanged."""
    if setting != "auto":
        return setting
    return "bfloat16" if device.type == "cpu" and cpu_has_native_bf16() else "float32"


def autocast(device: torch.device, compute_dtype: str) -> AbstractContextManager[Any]:
    """bfloat16 autocast on ``device`` when ``compute_dtype == 'bfloat16'``, else a no-op context."""
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=compute_dtype == "bfloat16")


def derived_generator(parent: torch.Generator, device: torch.device) -> torch.Generator:
    """A generator on ``device`` seeded from the next draw of ``parent`` (an independent stream)."""
    seed = int(torch.randint(0, 2**62, (1,), generator=parent))
    return torch.Generator(device=device).manual_seed(seed)


class Stopwatch:
    """Accumulates seconds per named phase; synchronises CUDA so that GPU work is counted."""

    def __init__(self, device: torch.device):
        self.device = device
        self.seconds: dict[str, float] = {}
        self._start: dict[str, float] = {}

    def start(self, name: str) -> None:
        """Begin timing ``name``."""
        self._start[name] = time.perf_counter()

    def stop(self, name: str) -> None:
        """End timing ``name`` and add the elapsed time."""
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        elapsed = time.perf_counter() - self._start.pop(name)
        self.seconds[name] = self.seconds.get(name, 0.0) + elapsed

    def pop(self) -> dict[str, float]:
        """Return the accumulated seconds and start afresh."""
        out, self.seconds = self.seconds, {}
        return out
