"""What machine a benchmark ran on, for its JSON: the CPU's name, its cores and whether it multiplies
bfloat16 natively. This project's CI machines change CPU between sessions (an AMX Sapphire Rapids, an
AVX2 EPYC), and a figure means nothing without the CPU next to it."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import torch

from curiofly.nets.precision import bf16_matmul_supported

__all__ = ["cpu_name", "machine_info"]


def cpu_name(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The CPU's model name (Linux: /proc/cpuinfo's first 'model name'; elsewhere `platform`'s)."""
    try:
        for line in cpuinfo.read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and value.strip():
                return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def machine_info() -> dict[str, str | int | bool]:
    """{cpu, cpu_count, bf16_native, torch}: the fields every ``curiofly bench --json`` carries."""
    return {
        "cpu": cpu_name(),
        "cpu_count": os.cpu_count() or 0,
        "bf16_native": bf16_matmul_supported("cpu"),
        "torch": torch.__version__,
    }
