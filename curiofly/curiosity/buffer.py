"""FIFO buffers of curiosity experience, on the run's device.

`SegmentBuffer` keeps HCM's newest ``capacity`` segments compactly: neighbouring segments of a copy share
all but one of their 2n steps, so it stores each needed step once as a row of per-step numbers and each
segment as the absolute row number where its window starts. A block of N = 16 copies x T = 1024 steps
of long episodes stores ~T rows per copy for ~T segments (13 floats a segment instead of 2n x 12 + n);
the row store grows only when short runs make windows overlap less, up to the naive size in the worst
case (every run exactly 2n long). Rows no live segment references are reclaimed when room is needed.

`TransitionBuffer` is ICM's plain ring of fixed-width transition rows.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from curiofly.curiosity.segments import gather_row_windows

__all__ = ["SegmentBuffer", "TransitionBuffer"]


class SegmentBuffer:
    """The newest ``capacity`` windows of ``window`` consecutive rows of ``channels`` numbers each.

    >>> buf = SegmentBuffer(capacity=2, window=3, channels=1, device="cpu")
    >>> buf.add(torch.arange(5.0).view(5, 1), torch.tensor([0, 1, 2]))  # 3 windows; the oldest drops
    >>> len(buf), buf.windows(torch.tensor([0, 1]))[:, :, 0].tolist()
    (2, [[1.0, 2.0, 3.0], [2.0, 3.0, 4.0]])
    """

    def __init__(
        self, capacity: int, window: int, channels: int, device: str | torch.device, initial_rows: int = 0
    ):
        self.capacity = capacity
        self.window = window
        self.channels = channels
        self.device = torch.device(device)
        self.rows = torch.zeros(max(initial_rows, window), channels, device=self.device)  # (R, C)
        self.row_base = 0  # absolute row number of self.rows[0]
        self.row_end = 0  # absolute row number one past the newest row
        self.starts = torch.zeros(capacity, dtype=torch.int64, device=self.device)  # (M,) ring, absolute
        self.head = 0  # slot of the oldest segment (0 until the ring first fills)
        self.count = 0

    def __len__(self) -> int:
        return self.count

    def add(self, rows: Tensor, starts: Tensor) -> None:
        """Append rows and the segments whose windows start at ``starts`` (indices into ``rows``).

        Args:
            rows: (R, C) new per-step rows.
            starts: (M,) int64 increasing window starts within ``rows``; each window must fit in ``rows``.
        """
        m = starts.numel()
        if m == 0:
            return
        if m > self.capacity:
            starts = starts[m - self.capacity :]
            m = self.capacity
        evict = max(0, self.count + m - self.capacity)
        if evict < self.count:
            oldest = int(self.starts[(self.head + evict) % self.capacity])
        else:
            oldest = self.row_end + int(starts[evict - self.count])
        self._make_room(min(oldest, self.row_end), rows.shape[0])
        at = self.row_end - self.row_base
        self.rows[at : at + rows.shape[0]] = rows
        slots = (self.head + self.count + torch.arange(m, device=self.device)) % self.capacity
        self.starts[slots] = starts.to(self.device) + self.row_end
        self.row_end += rows.shape[0]
        self.head = (self.head + evict) % self.capacity
        self.count = min(self.count + m, self.capacity)

    def _make_room(self, keep_from: int, new_rows: int) -> None:
        """Ensure ``new_rows`` fit after row_end, keeping rows from absolute row ``keep_from`` on."""
        if self.row_end + new_rows - self.row_base <= self.rows.shape[0]:
            return
        live = self.rows[keep_from - self.row_base : self.row_end - self.row_base]
        need = live.shape[0] + new_rows
        if need > self.rows.shape[0]:
            grown = torch.zeros(max(2 * self.rows.shape[0], need), self.channels, device=self.device)
            grown[: live.shape[0]] = live
            self.rows = grown
        else:
            self.rows[: live.shape[0]] = live.clone()
        self.row_base = keep_from

    def sample_slots(self, shape: tuple[int, ...], generator: torch.Generator) -> Tensor:
        """Uniform random live slots, with replacement: int64 of ``shape``."""
        if self.count == 0:
            raise ValueError("SegmentBuffer is empty: observe() a block with valid segments before sampling")
        return torch.randint(0, self.count, shape, generator=generator, device=self.device)

    def windows(self, slots: Tensor, first: int = 0, length: int | None = None) -> Tensor:
        """Rows ``first ... first + length - 1`` of the windows of ``slots`` (...,) -> (..., length, C).

        Defaults to the whole window; contiguous (one gather).
        """
        length = self.window - first if length is None else length
        if not 0 <= first and first + length <= self.window:
            raise ValueError(f"rows {first} ... {first + length - 1} are outside a window of {self.window}")
        start = self.starts[slots] - self.row_base + first  # (...,)
        windows = gather_row_windows(self.rows, start.reshape(-1), length)
        return windows.view(*slots.shape, length, self.channels)

    @property
    def stored_rows(self) -> int:
        """Rows held for the live segments (memory in use is about stored_rows x C x 4 bytes)."""
        if self.count == 0:
            return 0
        return self.row_end - int(self.starts[self.head])

    def state_dict(self) -> dict[str, Any]:
        """Live rows, window starts and ring position."""
        base = int(self.starts[self.head]) if self.count else self.row_end
        return {
            "rows": self.rows[base - self.row_base : self.row_end - self.row_base].clone(),
            "row_base": base,
            "row_end": self.row_end,
            "starts": self.starts.clone(),
            "head": self.head,
            "count": self.count,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what `state_dict` returned (capacity, window and channels must match)."""
        if state["starts"].shape[0] != self.capacity or state["rows"].shape[1] != self.channels:
            raise ValueError("SegmentBuffer state does not match this buffer's capacity/channels")
        rows = state["rows"].to(self.device)
        self.rows = torch.zeros(max(rows.shape[0], self.window), self.channels, device=self.device)
        self.rows[: rows.shape[0]] = rows
        self.row_base = int(state["row_base"])
        self.row_end = int(state["row_end"])
        self.starts = state["starts"].to(self.device).clone()
        self.head = int(state["head"])
        self.count = int(state["count"])


class TransitionBuffer:
    """Ring of the newest ``capacity`` rows of ``width`` numbers (ICM's (s_t, a_t, s_{t+1}) rows)."""

    def __init__(self, capacity: int, width: int, device: str | torch.device):
        self.capacity = capacity
        self.device = torch.device(device)
        self.data = torch.zeros(capacity, width, device=self.device)  # (M, width)
        self.position = 0  # next slot to write
        self.count = 0

    def __len__(self) -> int:
        return self.count

    def add(self, rows: Tensor) -> None:
        """Append (R, width) rows, overwriting the oldest when full."""
        if rows.shape[0] > self.capacity:
            rows = rows[-self.capacity :]
        r = rows.shape[0]
        slots = (self.position + torch.arange(r, device=self.device)) % self.capacity
        self.data[slots] = rows.to(self.data)
        self.position = (self.position + r) % self.capacity
        self.count = min(self.count + r, self.capacity)

    def sample(self, size: int, generator: torch.Generator) -> Tensor:
        """(size, width) rows drawn uniformly with replacement."""
        if self.count == 0:
            raise ValueError("TransitionBuffer is empty: observe() a block before sampling")
        idx = torch.randint(0, self.count, (size,), generator=generator, device=self.device)
        return self.data.index_select(0, idx)

    def state_dict(self) -> dict[str, Any]:
        """Contents, write position and fill."""
        return {"data": self.data[: self.count].clone(), "position": self.position, "count": self.count}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what `state_dict` returned."""
        data = state["data"].to(self.device)
        if data.shape[0] > self.capacity or data.shape[1] != self.data.shape[1]:
            raise ValueError("TransitionBuffer state does not match this buffer's capacity/width")
        self.data.zero_()
        self.data[: data.shape[0]] = data
        self.position = int(state["position"])
        self.count = int(state["count"])
