"""The compact FIFO of segments and the ring of transitions."""

from __future__ import annotations

import torch

from curiofly.curiosity.buffer import SegmentBuffer, TransitionBuffer


def _rows(first: int, count: int) -> torch.Tensor:
    """Rows whose single number is their global index, so windows show where they came from."""
    return torch.arange(first, first + count, dtype=torch.float32).view(-1, 1)


def test_fifo_keeps_the_newest_segments_and_their_rows() -> None:
    buf = SegmentBuffer(capacity=5, window=3, channels=1, device="cpu")
    buf.add(_rows(0, 6), torch.tensor([0, 1, 2, 3]))  # windows 0-2, 1-3, 2-4, 3-5
    buf.add(_rows(100, 4), torch.tensor([0, 1]))  # windows 100-102, 101-103: 6 > 5, the oldest goes
    assert len(buf) == 5
    got = {tuple(w[:, 0].tolist()) for w in buf.windows(torch.arange(5))}
    assert got == {
        (1.0, 2.0, 3.0),
        (2.0, 3.0, 4.0),
        (3.0, 4.0, 5.0),
        (100.0, 101.0, 102.0),
        (101.0, 102.0, 103.0),
    }


def test_rows_survive_compaction_and_growth() -> None:
    buf = SegmentBuffer(capacity=8, window=4, channels=1, device="cpu", initial_rows=4)
    expected: list[tuple[float, ...]] = []
    base = 0
    for block in range(20):
        count = 5 + block % 3  # runs of 5 ... 7 rows: 2 ... 4 windows each
        starts = torch.arange(count - 3)
        buf.add(_rows(base, count), starts)
        expected += [tuple(float(base + s + i) for i in range(4)) for s in starts.tolist()]
        base += 1000
    expected = expected[-8:]
    got = [tuple(w[:, 0].tolist()) for w in buf.windows(torch.arange(8))]
    assert sorted(got) == sorted(expected)
    assert buf.stored_rows <= 3 * 8 * 4  # rows of evicted segments were reclaimed
    sub = buf.windows(torch.arange(8), first=1, length=2)
    assert sub.shape == (8, 2, 1)


def test_segment_buffer_state_round_trip() -> None:
    buf = SegmentBuffer(capacity=4, window=2, channels=2, device="cpu")
    for _ in range(3):
        buf.add(torch.randn(5, 2), torch.tensor([0, 2, 3]))
    other = SegmentBuffer(capacity=4, window=2, channels=2, device="cpu")
    other.load_state_dict(buf.state_dict())
    slots = torch.arange(4)
    torch.testing.assert_close(other.windows(slots), buf.windows(slots))
    buf.add(torch.ones(3, 2), torch.tensor([1]))
    other.add(torch.ones(3, 2), torch.tensor([1]))
    torch.testing.assert_close(other.windows(slots), buf.windows(slots))
    g = torch.Generator().manual_seed(0)
    assert buf.sample_slots((2, 3), g).shape == (2, 3)


def test_transition_ring_overwrites_the_oldest() -> None:
    ring = TransitionBuffer(capacity=4, width=1, device="cpu")
    ring.add(_rows(0, 3))
    ring.add(_rows(3, 3))
    assert len(ring) == 4
    assert sorted(ring.data[:, 0].tolist()) == [2.0, 3.0, 4.0, 5.0]
    copy = TransitionBuffer(capacity=4, width=1, device="cpu")
    copy.load_state_dict(ring.state_dict())
    copy.add(_rows(6, 1))
    ring.add(_rows(6, 1))
    torch.testing.assert_close(copy.data, ring.data)
    assert ring.sample(7, torch.Generator().manual_seed(1)).shape == (7, 1)
