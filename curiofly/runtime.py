"""Process-wide settings of a run, in one place: the device, torch threads, denormal flushing, the
heap's policy, fresh-episode seeds.

Both algorithms' runs, the evaluation and the benchmarks take these from here, so a setting means the
same everywhere.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

import torch

__all__ = ["RESEED_STRIDE", "check_device", "configure_process", "episode_seed", "keep_heap"]


def check_device(text: str, available: bool = True) -> torch.device:
    """The torch device ``text`` names; ValueError if it names none or (``available``) one that this
    machine does not have.

    >>> check_device("cpu")
    device(type='cpu')
    """
    try:
        device = torch.device(text)
    except (RuntimeError, TypeError):
        raise ValueError(f"device {text!r} is not a torch device (e.g. 'cpu', 'cuda', 'cuda:1')") from None
    if available and device.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise ValueError(f"device {text!r}: this machine has no CUDA device (use 'cpu')")
        if device.index is not None and device.index >= count:
            raise ValueError(f"device {text!r}: this machine has {count} CUDA device(s), 0 ... {count - 1}")
    return device


RESEED_STRIDE = 1_000_003
"""A prime far above any iteration count: seed + RESEED_STRIDE * k never meets another run's seed + j."""


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
_HEAP_BLOCK_LIMIT = 32 << 20  # glibc's largest mmap threshold: blocks below it come from the heap
_HEAP_TRIM_LIMIT = 2**31 - 1  # mallopt's largest value: the heap's free top is (in effect) never trimmed


def keep_heap() -> bool:
    """Have glibc's malloc keep freed memory for reuse instead of handing it back to the kernel.

    By default glibc serves blocks above a (sliding) threshold with fresh ``mmap`` pages and unmaps
    them on free, and trims the heap's free top. Every large tensor a training step allocates (HCM's
    14 MB minibatch windows, the activations of its ten networks) then faults its pages in afresh, a
    few microseconds per 4 KiB page (docs/performance.md). Here blocks below 32 MiB come from the heap
    and freed memory stays there, so a step reuses the pages of the step before; the process's
    resident memory stays at its peak. Returns False (and changes nothing) where the C library is not
    glibc (macOS, Windows, musl).
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
        libc.gnu_get_libc_version  # noqa: B018 -- glibc only: musl has mallopt as a no-op stub
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    blocks = mallopt(_M_MMAP_THRESHOLD, _HEAP_BLOCK_LIMIT) == 1
    return blocks and mallopt(_M_TRIM_THRESHOLD, _HEAP_TRIM_LIMIT) == 1


def configure_process(
    threads: int, flush_denormal: bool, device: str | torch.device = "cpu", heap: bool = False
) -> None:
    """Apply a run's process-wide torch settings.

    Args:
        threads: torch.set_num_threads; 0 leaves torch's default (all cores).
        flush_denormal: flush denormal floats to zero on CPU (saturated tanh units otherwise slow
            backward passes 10x+).
        device: the run's device; denormal flushing applies to CPU runs only.
        heap: `keep_heap` (freed memory stays in the process for the next step's tensors).
    """
    if threads:
        torch.set_num_threads(threads)
    if flush_denormal and torch.device(device).type == "cpu":
        torch.set_flush_denormal(True)
    if heap:
        keep_heap()


def episode_seed(seed: int, k: int = 1) -> int:
    """The reset seed of fresh episodes, unseen with ``seed``: k = the iteration a resumed run restarts
    from, or 1 for the evaluation (episodes unseen in training).

    >>> episode_seed(0), episode_seed(5, 2)
    (1000003, 2000011)
    """
    return seed + RESEED_STRIDE * k
