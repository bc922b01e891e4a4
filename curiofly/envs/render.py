"""An RGB frame of one task copy: top view (x-y) and side view (x-z), drawn with matplotlib's Agg canvas.

Shows the vehicle (its collision circle), a yaw arrow, the recent trail, the obstacles, the goal and the
success region. matplotlib is imported only when a frame is drawn.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from curiofly.config import TaskConfig, VehicleConfig

__all__ = ["render_frame", "render_task_frame"]


def render_task_frame(
    task: TaskConfig,
    vehicle: VehicleConfig,
    pos: Sequence[float] | np.ndarray,
    yaw: float,
    obstacles: np.ndarray,
    trail: np.ndarray | None = None,
) -> np.ndarray:
    """`render_frame` of one copy of ``task``: its goal, arena, obstacles (the first ``num_obstacles``
    rows of ``obstacles``) and success region, the vehicle's collision circle."""
    spec = task.obstacle_spec
    return render_frame(
        pos=pos,
        yaw=yaw,
        obstacles=obstacles[: task.num_obstacles],
        goal=task.goal,
        arena_half_width=task.arena_half_width,
        max_altitude=task.max_altitude,
        obstacle_radius=spec.radius if spec else 0.0,
        vehicle_radius=vehicle.collision_radius,
        success_half_width=task.success_half_width_xy,
        trail=trail,
    )


def render_frame(
    pos: Sequence[float] | np.ndarray,
    yaw: float,
    obstacles: np.ndarray,
    goal: Sequence[float],
    arena_half_width: float = 10.0,
    max_altitude: float = 5.0,
    obstacle_radius: float = 0.25,
    vehicle_radius: float = 0.40,
    success_half_width: float = 0.5,
    trail: np.ndarray | None = None,
    size: tuple[int, int] = (640, 320),
) -> np.ndarray:
    """Draw one frame.

    Args:
        pos: vehicle position (x, y, z), m.
        yaw: vehicle yaw, rad.
        obstacles: (M, 2) obstacle centres (M may be 0).
        goal: goal position (x, y, z).
        arena_half_width, max_altitude: extent of the views (the crash limits), m.
        obstacle_radius, vehicle_radius, success_half_width: sizes drawn, m.
        trail: (T, 3) recent positions, oldest first, or None.
        size: (width, height) in pixels.

    Returns:
        (height, width, 3) uint8 RGB array.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Rectangle

    width, height = size
    dpi = 80
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    top, side = fig.subplots(1, 2, gridspec_kw={"width_ratios": (1, 1)})
    a = arena_half_width
    x, y, z = (float(v) for v in pos)
    gx, gy, gz = (float(v) for v in goal)

    top.set_xlim(-a, a)
    top.set_ylim(-a, a)
    top.set_aspect("equal")
    top.set_title("top (x-y)", fontsize=8)
    side.set_xlim(-a, a)
    side.set_ylim(0.0, max_altitude)
    side.set_title("side (x-z)", fontsize=8)
    for ax in (top, side):
        ax.tick_params(labelsize=6)

    h = success_half_width
    top.add_patch(Rectangle((gx - h, gy - h), 2 * h, 2 * h, color="tab:green", alpha=0.3))
    top.plot([gx], [gy], marker="*", color="tab:green", markersize=8)
    side.plot([gx], [gz], marker="*", color="tab:green", markersize=8)
    for ox, oy in np.asarray(obstacles, dtype=float).reshape(-1, 2):
        top.add_patch(Circle((ox, oy), obstacle_radius, color="tab:red"))
        side.add_patch(Rectangle((ox - obstacle_radius, 0.0), 2 * obstacle_radius, max_altitude,
                                 color="tab:red", alpha=0.4))  # fmt: skip
    if trail is not None and len(trail) > 1:
        top.plot(trail[:, 0], trail[:, 1], color="tab:blue", linewidth=0.8, alpha=0.6)
        side.plot(trail[:, 0], trail[:, 2], color="tab:blue", linewidth=0.8, alpha=0.6)
    top.add_patch(Circle((x, y), vehicle_radius, fill=False, color="tab:blue"))
    arrow = 1.2
    top.arrow(x, y, arrow * math.cos(yaw), arrow * math.sin(yaw), head_width=0.35, color="black")
    side.plot([x], [z], marker="o", color="tab:blue", markersize=5)
    side.axhline(0.0, color="gray", linewidth=1)

    fig.tight_layout()
    canvas.draw()
    frame = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    return frame
