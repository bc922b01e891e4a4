"""Process-wide settings of a run, in one place: the device, torch threads, denormal flushing,
fresh-episode seeds.

Both algorithms' runs, the evaluation and the benchmarks take these from here, so a setting means the
same everywhere.
"""

from __future__ import annotations

import torch

__all__ = ["RESEED_STRIDE", "check_device", "configure_process", "episode_seed"]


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


def configure_process(threads: int, flush_denormal: bool, device: str | torch.device = "cpu") -> None:
    """Apply a run's process-wide torch settings.

    Args:
        threads: torch.set_num_threads; 0 leaves torch's default (all cores).
        flush_denormal: flush denormal floats to zero on CPU (saturated tanh units otherwise slow
            backward passes 10x+).
        device: the run's device; denormal flushing applies to CPU runs only.
    """
    if threads:
        torch.set_num_threads(threads)
    if flush_denormal and torch.device(device).type == "cpu":
        torch.set_flush_denormal(True)


def episode_seed(seed: int, k: int = 1) -> int:
    """The reset seed of fresh episodes, unseen with ``seed``: k = the iteration a resumed run restarts
    from, or 1 for the evaluation (episodes unseen in training).

    >>> episode_seed(0), episode_seed(5, 2)
    (1000003, 2000011)
    """
    return seed + RESEED_STRIDE * k
