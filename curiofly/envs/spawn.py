"""Episode starts (SPEC §3): spawn sectors, ground/air spawns, random yaw, and obstacle placement.

Sampling runs outside any compiled region (a ``torch.Generator`` does not trace), vectorised over the M
starts asked for: each obstacle is drawn for all M at once and only the rare draws that break a distance
constraint are redrawn.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from curiofly.config import HoverConfig, L2FCConfig, TaskConfig
from curiofly.envs.observation import MAX_OBSTACLES

__all__ = [
    "NUM_SECTORS",
    "SECTOR_BANDS",
    "Starts",
    "place_obstacles",
    "sample_hover_starts",
    "sample_l2fc_starts",
    "sample_starts",
    "sector_bounds",
]

# The 12 cells of the 4 x 4 grid over the ring, SPEC §3 order. Bands along an axis, with inner half-width
# i and outer o: 0 = [-o, -i], 1 = [-i, 0], 2 = [0, i], 3 = [i, o]. Entries are (x band, y band).
SECTOR_BANDS: tuple[tuple[int, int], ...] = (
    (1, 3),  # 1: x [-5, 0],   y [5, 10]
    (0, 3),  # 2: x [-10, -5], y [5, 10]
    (0, 2),  # 3: x [-10, -5], y [0, 5]
    (1, 0),  # 4: x [-5, 0],   y [-10, -5]
    (0, 0),  # 5: x [-10, -5], y [-10, -5]
    (0, 1),  # 6: x [-10, -5], y [-5, 0]
    (2, 0),  # 7: x [0, 5],    y [-10, -5]
    (3, 0),  # 8: x [5, 10],   y [-10, -5]
    (3, 1),  # 9: x [5, 10],   y [-5, 0]
    (2, 3),  # 10: x [0, 5],   y [5, 10]
    (3, 3),  # 11: x [5, 10],  y [5, 10]
    (3, 2),  # 12: x [5, 10],  y [0, 5]
)
NUM_SECTORS = len(SECTOR_BANDS)


class Starts(NamedTuple):
    """M episode starts."""

    pos: Tensor  # (M, 3) spawn position, m
    yaw: Tensor  # (M,) rad
    roll: Tensor  # (M,) rad (0 unless random tilt is on)
    pitch: Tensor  # (M,) rad
    obstacles: Tensor  # (M, MAX_OBSTACLES, 2) obstacle centres; unused slots are 0


def sector_bounds(inner: float, outer: float) -> Tensor:
    """(12, 2, 2) float64 bounds [cell, axis (x, y), (low, high)] of the spawn cells, SPEC §3 order."""
    bands = ((-outer, -inner), (-inner, 0.0), (0.0, inner), (inner, outer))
    return torch.tensor([[bands[bx], bands[by]] for bx, by in SECTOR_BANDS], dtype=torch.float64)


def _uniform(shape: tuple[int, ...], low: float, high: float, gen: torch.Generator, like: Tensor) -> Tensor:
    """Uniform draws in [low, high) on ``like``'s device and dtype."""
    u = torch.rand(shape, generator=gen, device=like.device, dtype=like.dtype)
    return low + (high - low) * u


def _tilt(m: int, cfg: TaskConfig, gen: torch.Generator, like: Tensor) -> tuple[Tensor, Tensor]:
    """Roll and pitch (M,) each: zero (no draw) unless ``spawn_tilt_deg`` > 0."""
    if cfg.spawn_tilt_deg <= 0:
        zero = like.new_zeros(m)
        return zero, zero.clone()
    t = math.radians(cfg.spawn_tilt_deg)
    return _uniform((m,), -t, t, gen, like), _uniform((m,), -t, t, gen, like)


def place_obstacles(spawn_xy: Tensor, cfg: L2FCConfig, gen: torch.Generator) -> Tensor:
    """Place ``cfg.num_obstacles`` obstacles for each of M spawns.

    Obstacle j sits at g + f_j (p - g) + o_j (g the goal XY, the origin by default), f_j uniform in
    {lo..hi}/den, o_0 = 0 when ``obstacle_first_on_line``, else o_j ~ U([-h, h]^2). A draw is redone until
    it is at least ``obstacle_min_separation`` from every earlier obstacle and at least
    ``obstacle_min_dist_spawn`` / ``obstacle_min_dist_goal`` from the spawn point and the goal (XY) --
    the first obstacle too (the authors skipped its check: ``obstacle_check_first`` False does too).

    Args:
        spawn_xy: (M, 2) spawn positions.

    Returns:
        (M, MAX_OBSTACLES, 2) centres; slots past ``num_obstacles`` are 0.

    Raises:
        RuntimeError: if some obstacle is still invalid after ``obstacle_max_draws`` draws.
    """
    m = spawn_xy.shape[0]
    out = spawn_xy.new_zeros(m, MAX_OBSTACLES, 2)
    goal = spawn_xy.new_tensor(cfg.goal[:2])  # (2,)
    lo, hi = cfg.obstacle_fraction_numerators
    half = cfg.obstacle_offset_half_width
    for j in range(cfg.num_obstacles):
        pending = torch.arange(m, device=spawn_xy.device)
        for _ in range(cfg.obstacle_max_draws):
            k = pending.numel()
            if k == 0:
                break
            spawn = spawn_xy[pending]  # (k, 2)
            num = torch.randint(lo, hi + 1, (k,), generator=gen, device=spawn_xy.device)
            frac = num.to(spawn_xy.dtype) / cfg.obstacle_fraction_denominator
            if j == 0 and cfg.obstacle_first_on_line:
                offset = spawn.new_zeros(k, 2)
            else:
                offset = _uniform((k, 2), -half, half, gen, spawn)
            cand = goal + frac[:, None] * (spawn - goal) + offset  # (k, 2)
            ok = ((cand - spawn).norm(dim=-1) >= cfg.obstacle_min_dist_spawn) & (
                (cand - goal).norm(dim=-1) >= cfg.obstacle_min_dist_goal
            )
            if j == 0 and not cfg.obstacle_check_first:  # the authors' code skipped these checks
                ok = torch.ones_like(ok)
            if j > 0:
                sep = (cand[:, None, :] - out[pending, :j]).norm(dim=-1)  # (k, j)
                ok &= (sep >= cfg.obstacle_min_separation).all(dim=-1)
            out[pending[ok], j] = cand[ok]
            pending = pending[~ok]
        if pending.numel() > 0:
            raise RuntimeError(
                f"could not place obstacle {j} for {pending.numel()} spawns in {cfg.obstacle_max_draws} "
                "draws: the L2FCConfig obstacle distance constraints cannot be met"
            )
    return out


def sample_l2fc_starts(
    cfg: L2FCConfig, sectors: Tensor, gen: torch.Generator, dtype: torch.dtype = torch.float32
) -> Starts:
    """Draw L2FC starts, one per entry of ``sectors``.

    Args:
        cfg: the task config.
        sectors: (M,) int64 cell indices 0..11 (cell k + 1 of SPEC §3).
        gen: generator of the spawn stream (its device is used).
        dtype: float dtype of the result.
    """
    m = sectors.shape[0]
    like = torch.empty(0, device=sectors.device, dtype=dtype)
    bounds = sector_bounds(cfg.spawn_inner_half_width, cfg.spawn_outer_half_width)
    bounds = bounds.to(device=sectors.device, dtype=dtype)[sectors]  # (M, 2, 2)
    u = torch.rand((m, 2), generator=gen, device=like.device, dtype=dtype)
    xy = bounds[..., 0] + (bounds[..., 1] - bounds[..., 0]) * u  # (M, 2)
    # A draw that rounds onto the arena edge would crash at once; keep it strictly inside.
    edge = torch.nextafter(like.new_tensor(cfg.arena_half_width), like.new_tensor(0.0))
    xy = torch.maximum(torch.minimum(xy, edge), -edge)
    ground = torch.rand((m,), generator=gen, device=like.device, dtype=dtype) < cfg.ground_spawn_probability
    z_air = _uniform((m,), cfg.spawn_z_range[0], cfg.spawn_z_range[1], gen, like)
    z = torch.where(ground, torch.full_like(z_air, cfg.ground_spawn_z), z_air)
    yaw = _uniform((m,), -cfg.spawn_yaw_half_range, cfg.spawn_yaw_half_range, gen, like)
    roll, pitch = _tilt(m, cfg, gen, like)
    obstacles = place_obstacles(xy, cfg, gen)
    return Starts(torch.cat((xy, z[:, None]), dim=-1), yaw, roll, pitch, obstacles)


def sample_hover_starts(
    cfg: HoverConfig, m: int, gen: torch.Generator, dtype: torch.dtype = torch.float32
) -> Starts:
    """Draw M Hover starts: uniform in the ball of ``spawn_radius`` around the goal, redrawn below
    ``spawn_min_z``; random yaw; no obstacles."""
    device = gen.device
    like = torch.empty(0, device=device, dtype=dtype)
    goal = like.new_tensor(cfg.goal)
    pos = like.new_zeros(m, 3)
    pending = torch.arange(m, device=device)
    for _ in range(1000):
        k = pending.numel()
        if k == 0:
            break
        direction = torch.randn((k, 3), generator=gen, device=device, dtype=dtype)
        direction = direction / direction.norm(dim=-1, keepdim=True).clamp(min=1e-12)
        radius = cfg.spawn_radius * torch.rand((k, 1), generator=gen, device=device, dtype=dtype) ** (1 / 3)
        cand = goal + radius * direction
        ok = cand[:, 2] >= cfg.spawn_min_z
        pos[pending[ok]] = cand[ok]
        pending = pending[~ok]
    if pending.numel() > 0:
        raise RuntimeError("HoverConfig.spawn_min_z leaves almost none of the spawn ball")
    yaw = _uniform((m,), -cfg.spawn_yaw_half_range, cfg.spawn_yaw_half_range, gen, like)
    roll, pitch = _tilt(m, cfg, gen, like)
    return Starts(pos, yaw, roll, pitch, like.new_zeros(m, MAX_OBSTACLES, 2))


def sample_starts(
    cfg: TaskConfig, sectors: Tensor, gen: torch.Generator, dtype: torch.dtype = torch.float32
) -> Starts:
    """Dispatch on the task: L2FC uses ``sectors`` (M,), Hover only their count."""
    if isinstance(cfg, L2FCConfig):
        return sample_l2fc_starts(cfg, sectors, gen, dtype)
    if isinstance(cfg, HoverConfig):
        return sample_hover_starts(cfg, sectors.shape[0], gen, dtype)
    raise TypeError(f"no spawn sampler for {type(cfg).__name__}; expected L2FCConfig or HoverConfig")
