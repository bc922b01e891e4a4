"""HCM's segments as pure tensor functions: curiosity states, windows, masks, F_WP, Γ and the κ-spread.

Conventions. A copy's steps form a time-major sequence of S steps ``(S, N, ...)``. A *centre* e needs the
2n-step window e - n ... e + n - 1: ζ_back = steps e - n ... e - 1, ζ_fwd = steps e ... e + n - 1. The
possible centres are e = n ... S - n; arrays over them, ``(S - 2n + 1, N)``, are indexed by the window
start c = e - n. A window is valid when all its steps are present (real data, not the empty carry of a
first rollout) and, unless segments may cross episodes, no episode ends at window rows 0 ... 2n - 2 (an
episode may end at the last row: the window's states are then all of one episode).

Per-step rows stored for HCM have ``D + 2`` numbers: the D = 12 curiosity-state numbers, the value Γ
takes at that step (r_ext, or the episode-end reward for the authors' Γ), and a constant 1 (it carries
the encoders' bias inside their matmul).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = [
    "covered_steps",
    "curiosity_states",
    "gather_row_windows",
    "gather_windows",
    "spread",
    "spread_kernel",
    "valid_centres",
    "waypoints",
]


def curiosity_states(obs: Tensor, indices: tuple[int, ...], round_decimals: int | None) -> Tensor:
    """The curiosity state of each observation: ``obs[..., indices]``, optionally rounded.

    Args:
        obs: (..., O) raw observations.
        indices: observation entries to keep (position first, then the rotation matrix by default).
        round_decimals: round to this many decimals (the authors' 2) or None to keep as is.

    Returns:
        (..., len(indices)) float32.
    """
    index = torch.tensor(indices, device=obs.device)
    states = obs.index_select(-1, index).float()
    return states if round_decimals is None else torch.round(states, decimals=round_decimals)


def waypoints(back: Tensor, fwd: Tensor) -> Tensor:
    """F_WP(Λ): ζ_back[i].pos - ζ_fwd[i].pos at i = 0, n/2, n - 1, concatenated (SPEC §7).

    Args:
        back: (..., n, D) ζ_back; entries 0-2 of the last dim are the position.
        fwd: (..., n, D) ζ_fwd.

    Returns:
        (..., 9): the first, middle and last position difference.
    """
    n = back.shape[-2]
    rows = torch.tensor([0, n // 2, n - 1], device=back.device)
    diff = back[..., :3].index_select(-2, rows) - fwd[..., :3].index_select(-2, rows)  # (..., 3, 3)
    return diff.flatten(-2)


def valid_centres(present: Tensor, boundary: Tensor, n: int, cross_episodes: bool) -> Tensor:
    """Which centres have a full, usable window.

    Args:
        present: (S, N) bool, the step holds real data.
        boundary: (S, N) bool, an episode ended at the step (terminated or truncated).
        n: segment length.
        cross_episodes: ignore ``boundary`` (the authors' segments ran across resets).

    Returns:
        (S - 2n + 1, N) bool over window starts c = 0 ... S - 2n (centre c + n); empty if S < 2n.
    """
    s, num = present.shape
    count = s - 2 * n + 1
    if count <= 0:
        return torch.zeros(0, num, dtype=torch.bool, device=present.device)
    zero = torch.zeros(1, num, dtype=torch.int64, device=present.device)
    absent = torch.cat([zero, (~present).long().cumsum(0)])  # (S + 1, N) prefix counts
    ok = (absent[2 * n : 2 * n + count] - absent[:count]) == 0  # rows c ... c + 2n - 1 all present
    if not cross_episodes:
        ends = torch.cat([zero, boundary.long().cumsum(0)])
        ok &= (ends[2 * n - 1 : 2 * n - 1 + count] - ends[:count]) == 0  # no end at rows c ... c + 2n - 2
    return ok


def covered_steps(valid: Tensor, n: int) -> Tensor:
    """Steps inside at least one valid window: (S - 2n + 1, N) bool -> (S, N) bool."""
    count, num = valid.shape
    s = count + 2 * n - 1
    padded = torch.zeros(s + 1, num, dtype=torch.int64, device=valid.device)
    padded[1 : count + 1] = valid.long()
    prefix = padded.cumsum(0)  # prefix[i] = number of valid starts < i
    steps = torch.arange(s, device=valid.device)
    low = (steps - 2 * n + 1).clamp(min=0)
    high = (steps + 1).clamp(max=count)
    return (prefix[high] - prefix[low]) > 0


def spread_kernel(n: int, kappa: float, divide_by_n: bool = True) -> Tensor:
    """Weights of the κ-spread over offsets x = -(n - 1) ... n - 1: κ^|x| (/ n), the centre once.

    >>> spread_kernel(3, 0.5)
    tensor([0.0833, 0.1667, 0.3333, 0.1667, 0.0833])
    """
    offsets = torch.arange(-(n - 1), n, dtype=torch.float64).abs()
    kernel = kappa**offsets
    return (kernel / n if divide_by_n else kernel).float()


def spread(bonus: Tensor, kernel: Tensor) -> Tensor:
    """Spread each step's bonus over its neighbours: r_int,t±x += κ^x b_t (/ n), as one 1-D convolution.

    Args:
        bonus: (S, N) bonus at centre steps, zero elsewhere.
        kernel: (2n - 1,) symmetric weights from `spread_kernel`.

    Returns:
        (S, N); contributions beyond either end of the sequence are dropped.
    """
    half = (kernel.numel() - 1) // 2
    x = bonus.t().unsqueeze(1)  # (N, 1, S)
    out = F.conv1d(x, kernel.to(bonus).view(1, 1, -1), padding=half)  # symmetric: correlation = convolution
    return out.squeeze(1).t()


def gather_windows(sequence: Tensor, copy: Tensor, start: Tensor, length: int) -> Tensor:
    """Windows of ``length`` consecutive steps: (N, S, C) copy-major sequence -> (M, length, C), contiguous.

    Args:
        sequence: (N, S, C), contiguous along S per copy.
        copy: (M,) int64 copy index of each window.
        start: (M,) int64 first step of each window.
        length: window length.
    """
    n, s, c = sequence.shape
    # No window asked for crosses into the next copy (start <= S - length), so the flat rows serve.
    return gather_row_windows(sequence.reshape(n * s, c), copy * s + start, length)


def gather_row_windows(rows: Tensor, start: Tensor, length: int) -> Tensor:
    """Windows of ``length`` consecutive rows of contiguous (R, C) ``rows`` that start at ``start``
    (M,) int64 -> (M, length, C), contiguous.

    Window i is rows i ... i + length - 1, one flat row of a 2-D overlapping view of the rows: one
    block copy per window, several times faster than gathering row by row.
    """
    r, c = rows.shape
    windows = rows.as_strided((r - length + 1, length * c), (c, 1))
    return windows.index_select(0, start).view(-1, length, c)
