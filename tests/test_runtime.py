"""`curiofly.runtime.keep_heap`: freed memory is reused, not faulted in afresh from the kernel."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

# Two 20 MiB blocks per round, written and freed together (through the C library itself, so that no
# allocator above it pads or caches): glibc by default trims the 40 MiB its heap's top then holds, so
# every round faults ~10,000 fresh 4 KiB pages in (102,080 in 10 rounds measured); a kept heap reuses
# them.
_ROUNDS = """
import ctypes, resource, sys
from curiofly.runtime import keep_heap
kept = keep_heap() if sys.argv[1] == "keep" else None
libc = ctypes.CDLL(None)
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
size = 20 << 20
def round_():
    a, b = libc.malloc(size), libc.malloc(size)
    ctypes.memset(a, 1, size); ctypes.memset(b, 1, size)
    libc.free(a); libc.free(b)
for _ in range(3):
    round_()
start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    round_()
print(kept, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - start)
"""


def _faults(mode: str) -> tuple[str, int]:
    out = subprocess.run(
        [sys.executable, "-c", _ROUNDS, mode], check=True, capture_output=True, text=True
    ).stdout.split()
    return out[0], int(out[1])


@pytest.mark.skipif(
    sys.platform != "linux" or platform.libc_ver()[0] != "glibc", reason="keep_heap acts on glibc only"
)
def test_a_kept_heap_reuses_freed_pages() -> None:
    kept, faults = _faults("keep")
    assert kept == "True"
    assert faults < 500, f"{faults} page faults in 10 rounds of 40 MiB: freed memory was not reused"
    _, default = _faults("default")
    assert default > 20_000, default  # the premise: glibc alone faults the rounds in


def test_keep_heap_is_a_no_op_off_glibc(monkeypatch: pytest.MonkeyPatch) -> None:
    from curiofly import runtime

    monkeypatch.setattr(runtime.sys, "platform", "darwin")
    assert runtime.keep_heap() is False
