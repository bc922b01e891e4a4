"""Flights of a trained policy from random spawns, top view and 3-D: the paper's figure 5 (SPEC §9).

Two steps, kept apart so a figure can be drawn from any trajectories dict (synthetic ones in tests, a
later ``curiofly play``):

- `collect_flights`: K episodes of a run's deterministic policy, through the same loader, env and
  evaluation loop as ``curiofly eval`` (`curiofly.train.evaluate`);
- `draw_flights`: the figure from ``EvalResult.trajectories`` (positions (k, L, 3), world yaw (k, L),
  obstacles (k, 3, 2), lengths (k,), goal (3,), success / crashed / obstacle_hit (k,) and optionally
  crash_reason (k,)), written as PNG and PDF side by side.

    curiofly plot flights runs/l2fc-ppo-hcm-s0
    curiofly plot flights runs/l2fc-ppo-hcm-s0 --episodes 3 --seed 7 --out figures/flights.png

Each episode's obstacles are drawn with its number (the layout is redrawn at every spawn), the path is
coloured by time on one scale for all episodes, black arrows show the vehicle's heading every 0.5 s.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FlightScene", "collect_flights", "draw_flights", "main", "outcome_text", "plot_flights"]

_MARKERS = ("o", "s", "^", "D", "v", "P", "h", "p")  # spawn marker of flight i (cycled)
_COLOURS = ("tab:red", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "0.4")
"""Flight i's obstacles and spawn marker (cycled); apart from viridis, which colours the paths by time."""


@dataclass(frozen=True)
class FlightScene:
    """The task geometry under the flights (defaults: SPEC §3's L2FC) and the time step of a sample."""

    obstacle_radius: float = 0.25
    """Radius of the vertical cylinders, m."""
    collision_radius: float = 0.40
    """Vehicle collision radius, m: an obstacle is hit closer than obstacle + collision radius (dashed)."""
    arena_half_width: float = 10.0
    """Crash at |x| or |y| >= this, m."""
    goal_half_width: float = 0.5
    """Goal region: |x - gx| and |y - gy| below this, m."""
    goal_half_height: float = 0.25
    """Goal region: |z - gz| below this, m."""
    dt: float = 0.01
    """Seconds between two trajectory samples (the env step: sim dt x action_repeat)."""
    arrow_every_s: float = 0.5
    """A yaw arrow every this many seconds of flight."""
    label: str = ""
    """Figure title (e.g. the run and its iteration); empty: none."""

    @classmethod
    def from_config(cls, cfg: Any, label: str = "") -> FlightScene:
        """The scene of a run's config (`TrainConfig` or SAC's), with ``label`` as the title."""
        task = cfg.task_config
        return cls(
            obstacle_radius=float(getattr(task, "obstacle_radius", cls.obstacle_radius)),
            collision_radius=float(cfg.vehicle.collision_radius),
            arena_half_width=float(task.arena_half_width),
            goal_half_width=float(task.success_half_width_xy),
            goal_half_height=float(task.success_half_height),
            dt=float(cfg.sim.dt * task.action_repeat),
            label=label,
        )


def collect_flights(
    run: str | Path, episodes: int = 2, seed: int = -1, checkpoint: str = "", device: str = ""
) -> tuple[dict[str, np.ndarray], FlightScene]:
    """``episodes`` flights of a run folder's deterministic policy, one per env copy, from random spawns.

    Args:
        run: a run folder written by ``curiofly train`` (PPO, PPO+curiosity or SAC).
        episodes: K, the flights (each copy's first episode; copy i starts in spawn cell i + 1).
        seed: env seed; -1: the evaluation's default (the run's seed + 1000003).
        checkpoint: a checkpoint file instead of the run's newest.
        device: torch device; empty: the run's.

    Returns:
        (trajectories as in ``EvalResult.trajectories``, the scene of the run's task).
    """
    from curiofly.train.evaluate import build_eval_env, eval_seed, evaluate_policy, load_run_policy

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    cfg, policy, state = load_run_policy(run, checkpoint, device)
    seed = eval_seed(cfg, seed)
    env = build_eval_env(cfg, episodes, seed)
    task = cfg.task_config
    result = evaluate_policy(policy, env, episodes, episodes, seed, task.goal, task.yaw_freeze_half_width)
    counters = state.get("counters", {})
    label = f"{Path(run).resolve().name}: {cfg.algo} on {cfg.task}"
    if "iteration" in counters:
        label += f", iteration {int(counters['iteration'])}"
    if "env_steps" in counters:
        steps = int(counters["env_steps"])
        label += f" ({steps / 1e6:.2f} M env steps)" if steps >= 100_000 else f" ({steps:,} env steps)"
    label += f"; deterministic policy, eval seed {seed}"
    return result.trajectories, FlightScene.from_config(cfg, label)


def outcome_text(traj: dict[str, np.ndarray], i: int, scene: FlightScene = FlightScene()) -> str:
    """How flight ``i`` ended, with its time: 'success at 9.8 s (in goal region from 7.6 s)',
    'crash (ground) at 0.2 s', 'obstacle hit at 3.1 s', 'timeout at 30.0 s, 2.4 m from the goal'."""
    length = int(traj["lengths"][i])
    t_end = (length - 1) * scene.dt  # samples are the spawn and one per step
    pos = traj["positions"][i, :length].astype(np.float64)
    goal = np.asarray(traj["goal"], dtype=np.float64)
    if bool(traj["success"][i]):
        err = np.abs(pos - goal)
        inside = (err[:, 0] < scene.goal_half_width) & (err[:, 1] < scene.goal_half_width)
        inside &= err[:, 2] < scene.goal_half_height
        first = f" (in goal region from {np.argmax(inside) * scene.dt:.1f} s)" if inside.any() else ""
        return f"success at {t_end:.1f} s{first}"
    if bool(traj["obstacle_hit"][i]):
        return f"obstacle hit at {t_end:.1f} s"
    if bool(traj["crashed"][i]):
        reason = ""
        if "crash_reason" in traj:
            from curiofly.envs.termination import CRASH_REASONS

            code = int(traj["crash_reason"][i])
            reason = f" ({CRASH_REASONS.get(code, str(code)).replace('_', ' ')})" if code else ""
        return f"crash{reason} at {t_end:.1f} s"
    return f"timeout at {t_end:.1f} s, {np.linalg.norm(pos[-1] - goal):.1f} m from the goal"


def _limits(traj: dict[str, np.ndarray], scene: FlightScene) -> tuple[np.ndarray, np.ndarray]:
    """(low (3,), high (3,)) of the view: paths, obstacles and goal with a margin, square in XY."""
    pos = traj["positions"].reshape(-1, 3)
    pts = [pos[np.isfinite(pos).all(-1)]]
    goal = np.asarray(traj["goal"], dtype=np.float64)
    pts.append(goal[None] + [[-1.0, -1.0, -goal[2]], [1.0, 1.0, 0.5]])
    obs = traj["obstacles"].reshape(-1, 2)
    obs = obs[np.isfinite(obs).all(-1)]
    reach = scene.obstacle_radius + scene.collision_radius
    if obs.size:
        pts.append(np.concatenate([obs - reach, np.zeros((len(obs), 1))], -1))
        pts.append(np.concatenate([obs + reach, np.zeros((len(obs), 1))], -1))
    allp = np.concatenate(pts)
    low, high = allp.min(0) - [0.7, 0.7, 0.0], allp.max(0) + [0.7, 0.7, 0.3]
    # A square XY window (equal aspect fills its panel); obstacles may lie outside the arena (their
    # offsets reach 2 m past the spawn-goal line), so the window is not clipped to it.
    centre, half = (low[:2] + high[:2]) / 2, float((high[:2] - low[:2]).max()) / 2
    low[:2], high[:2] = centre - half, centre + half
    low[2] = 0.0
    return low, high


def _arrows(pos: np.ndarray, yaw: np.ndarray, every: int) -> tuple[np.ndarray, np.ndarray]:
    """(points (M, 3), unit headings (M, 2)) every ``every`` samples of one flight."""
    idx = np.arange(0, len(pos), max(every, 1))
    idx = idx[np.isfinite(yaw[idx]) & np.isfinite(pos[idx]).all(-1)]
    return pos[idx], np.stack([np.cos(yaw[idx]), np.sin(yaw[idx])], -1)


def draw_flights(
    traj: dict[str, np.ndarray], out: str | Path, scene: FlightScene = FlightScene()
) -> tuple[Path, Path]:
    """Draw the flights of ``traj`` (``EvalResult.trajectories``) to ``out`` as PNG and PDF.

    Left: the top view (obstacles, their hit distance dashed, goal region, spawns, the path coloured by
    time, yaw arrows, the arena bounds) at equal aspect; right: the same in 3-D with the obstacles as
    cylinders. Each file is written to a temporary name and renamed, never left half-written.

    Args:
        traj: the trajectories dict; every array's first axis is the flight k.
        out: ``PATH.png`` or ``PATH.pdf``; both ``PATH.png`` and ``PATH.pdf`` are written.
        scene: task geometry and time step.

    Returns:
        (PNG path, PDF path).

    >>> import numpy as np, tempfile, pathlib
    >>> t = np.linspace(0, 1, 101)[:, None]
    >>> traj = {"positions": ((1 - t) * [[-6.0, 7.0, 0.1]] + t * [[0.0, 0.0, 1.5]])[None],
    ...         "yaw": np.zeros((1, 101)), "obstacles": np.array([[[-3.0, 3.5], [-4.0, 5.0], [1.0, 2.0]]]),
    ...         "lengths": np.array([101]), "goal": np.array([0.0, 0.0, 1.5]),
    ...         "success": np.array([True]), "crashed": np.array([False]), "obstacle_hit": np.array([False])}
    >>> png, pdf = draw_flights(traj, pathlib.Path(tempfile.mkdtemp()) / "f.png")
    >>> png.stat().st_size > 0 and pdf.suffix == ".pdf"
    True
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Rectangle
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    out = Path(out)
    if out.suffix.lower() not in (".png", ".pdf"):
        raise ValueError(f"--out must end in .png or .pdf, got {out}")
    png, pdf = out.with_suffix(".png"), out.with_suffix(".pdf")
    k = int(traj["positions"].shape[0])
    if k < 1:
        raise ValueError("draw_flights: the trajectories dict holds no flight")
    lengths = np.asarray(traj["lengths"], dtype=np.int64)
    goal = np.asarray(traj["goal"], dtype=np.float64)
    t_max = max(float((lengths.max() - 1) * scene.dt), scene.dt)
    norm = plt.Normalize(0.0, t_max)
    cmap = plt.get_cmap("viridis")
    every = int(round(scene.arrow_every_s / scene.dt))
    low, high = _limits(traj, scene)
    span = float(max(high[0] - low[0], high[1] - low[1]))
    arrow = 0.03 * span  # yaw arrow length, m

    plt.rcParams.update({"font.size": 10, "axes.titlesize": 11})
    fig = plt.figure(figsize=(13.0, 6.6))
    grid = fig.add_gridspec(1, 3, width_ratios=(1.0, 1.25, 0.03), wspace=0.12)
    top = fig.add_subplot(grid[0])
    ax3 = fig.add_subplot(grid[1], projection="3d")
    bar_ax = fig.add_subplot(grid[2])
    handles: list[Any] = []
    hw, hh = scene.goal_half_width, scene.goal_half_height
    reach = scene.obstacle_radius + scene.collision_radius

    # Arena bounds and goal region.
    a = scene.arena_half_width
    top.add_patch(Rectangle((-a, -a), 2 * a, 2 * a, fill=False, ls="-", lw=1.6, ec="k", zorder=1))
    top.add_patch(
        Rectangle((goal[0] - hw, goal[1] - hw), 2 * hw, 2 * hw, fc="tab:green", alpha=0.25, ec="tab:green",
                  lw=1.2, zorder=2)
    )  # fmt: skip
    top.plot(*goal[:2], marker="+", color="tab:green", ms=10, mew=1.5, zorder=6)
    handles.append(Rectangle((0, 0), 1, 1, fc="tab:green", alpha=0.35, ec="tab:green", label="goal region"))
    _box3d(ax3, goal, hw, hh)

    z_top = max(float(high[2]), goal[2] + hh + 0.5)
    for i in range(k):
        n = int(lengths[i])
        pos = np.asarray(traj["positions"][i, :n], dtype=np.float64)
        yaw = np.asarray(traj["yaw"][i, :n], dtype=np.float64)
        times = np.arange(n) * scene.dt
        marker = _MARKERS[i % len(_MARKERS)]
        colour = _COLOURS[i % len(_COLOURS)] if k > 1 else "0.45"
        tag = str(i + 1) if k > 1 else ""

        # Obstacles: the cylinder, its hit distance (dashed) and the flight's number.
        for ox, oy in np.asarray(traj["obstacles"][i], dtype=np.float64):
            if not (math.isfinite(ox) and math.isfinite(oy)):
                continue
            top.add_patch(Circle((ox, oy), scene.obstacle_radius, fc=colour, ec="k", lw=0.8, zorder=3))
            top.add_patch(Circle((ox, oy), reach, fill=False, ec=colour, ls="--", lw=1.0, zorder=3))
            if tag:
                top.annotate(tag, (ox, oy + reach), xytext=(0, 1), textcoords="offset points", ha="center",
                             va="bottom", fontsize=8, color=colour, weight="bold")  # fmt: skip
            _cylinder3d(ax3, ox, oy, scene.obstacle_radius, z_top, colour)

        # The path, coloured by time.
        seg = np.stack([pos[:-1], pos[1:]], 1)  # (n - 1, 2, 3)
        line = LineCollection(seg[..., :2], cmap=cmap, norm=norm, lw=2.2, zorder=4)
        line.set_array(times[:-1])
        top.add_collection(line)
        line3 = Line3DCollection(seg, cmap=cmap, norm=norm, lw=2.0)
        line3.set_array(times[:-1])
        ax3.add_collection3d(line3)

        # Yaw arrows every 0.5 s.
        at, head = _arrows(pos, yaw, every)
        top.quiver(at[:, 0], at[:, 1], head[:, 0] * arrow, head[:, 1] * arrow, angles="xy",
                   scale_units="xy", scale=1, width=0.0025, headwidth=4, headlength=4, headaxislength=3.5,
                   color="0.1", alpha=0.8, zorder=5)  # fmt: skip
        ax3.quiver(at[:, 0], at[:, 1], at[:, 2], head[:, 0], head[:, 1], 0 * head[:, 0], length=1.3 * arrow,
                   color="0.1", alpha=0.8, lw=0.7, arrow_length_ratio=0.4)  # fmt: skip

        # Spawn and end markers.
        start, end = pos[0], pos[-1]
        top.plot(*start[:2], marker=marker, ms=10, mfc=colour, mec="k", mew=1.2, zorder=7)
        ax3.plot(*start[:, None], marker=marker, ms=7, mfc=colour, mec="k", mew=1.0)
        if tag:
            top.annotate(tag, start[:2], xytext=(7, 5), textcoords="offset points", fontsize=9, weight="bold",
                         color=colour)  # fmt: skip
        ended = bool(traj["crashed"][i]) or bool(traj["obstacle_hit"][i])
        end_style = _end_style(bool(traj["success"][i]), ended)
        top.plot(*end[:2], zorder=8, **end_style)  # above the spawn: a crash at spawn shows both
        ax3.plot(*end[:, None], **end_style)
        name = f"flight {tag}: " if tag else ""
        handles.append(
            Line2D([], [], ls="none", marker=marker, ms=8, mfc=colour, mec="k", mew=1.2,
                   label=f"{name}{outcome_text(traj, i, scene)}")
        )  # fmt: skip

    handles += [
        Line2D([], [], ls="none", label="end: success", **{**_end_style(True, False), "ms": 11}),
        Line2D([], [], ls="none", label="end: crash", **{**_end_style(False, True), "ms": 9}),
        Line2D([], [], ls="none", label="end: timeout", **{**_end_style(False, False), "ms": 7}),
        Line2D([], [], color="0.35", ls="--", lw=1.0, label=f"obstacle hit distance ({reach:.2f} m)"),
        Line2D([], [], color="k", lw=1.6, label=f"arena bound (|x|, |y| = {a:g} m)"),
        Line2D([], [], color="k", marker=r"$\rightarrow$", ls="none", ms=12,
               label=f"heading (yaw), every {scene.arrow_every_s:g} s"),
    ]  # fmt: skip

    top.set(xlim=(low[0], high[0]), ylim=(low[1], high[1]), xlabel="x (m)", ylabel="y (m)",
            title="top view")  # fmt: skip
    top.set_aspect("equal", adjustable="box")
    top.grid(True, lw=0.4, alpha=0.5)
    ax3.set(xlim=(low[0], high[0]), ylim=(low[1], high[1]), zlim=(0.0, z_top), xlabel="x (m)",
            ylabel="y (m)", zlabel="z (m)", title="3-D view")  # fmt: skip
    dx, dy = high[0] - low[0], high[1] - low[1]
    # true scale in XY; z stretched to at least 0.45 of the width (flights are 1-3 m high, 5-10 m long)
    ax3.set_box_aspect((dx, dy, max(z_top, 0.45 * max(dx, dy))), zoom=1.1)
    ax3.view_init(elev=28, azim=-60)
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    cbar = fig.colorbar(sm, cax=bar_ax)
    cbar.set_label("time since spawn (s)")
    fig.legend(handles=handles, loc="lower center", ncol=min(3, len(handles)), fontsize=9, frameon=False)
    if scene.label:
        fig.suptitle(scene.label, fontsize=11)
    fig.subplots_adjust(left=0.05, right=0.94, top=0.9, bottom=0.06 + 0.035 * math.ceil(len(handles) / 3))
    png.parent.mkdir(parents=True, exist_ok=True)
    for path, dpi in ((png, 150), (pdf, None)):
        tmp = path.with_name(path.stem + ".tmp" + path.suffix)
        fig.savefig(tmp, dpi=dpi)
        tmp.replace(path)
    plt.close(fig)
    return png, pdf


def _end_style(success: bool, crashed: bool) -> dict[str, Any]:
    """Marker of a flight's last position: green star (success), black cross (crash), grey dot (timeout)."""
    if success:
        return dict(marker="*", ms=14, color="tab:green", mec="k", mew=0.6)
    if crashed:
        return dict(marker="X", ms=9, color="k", mec="w", mew=0.8)
    return dict(marker="o", ms=8, color="0.6", mec="k", mew=0.6)


def _cylinder3d(ax: Any, x: float, y: float, r: float, height: float, colour: str) -> None:
    """A vertical cylinder from the ground to ``height`` as a translucent surface."""
    theta, z = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.array([0.0, height]))
    ax.plot_surface(x + r * np.cos(theta), y + r * np.sin(theta), z, color=colour, alpha=0.3, lw=0,
                    shade=False)  # fmt: skip
    ring = np.linspace(0, 2 * np.pi, 40)
    for h in (0.0, height):
        ax.plot(x + r * np.cos(ring), y + r * np.sin(ring), h, color="0.25", lw=0.6)


def _box3d(ax: Any, centre: np.ndarray, hw: float, hh: float) -> None:
    """The goal region's wireframe box."""
    cx, cy, cz = centre
    xs, ys, zs = (cx - hw, cx + hw), (cy - hw, cy + hw), (cz - hh, cz + hh)
    corners = [(x, y, z) for x in xs for y in ys for z in zs]
    for p in corners:
        for q in corners:
            if p < q and sum(a != b for a, b in zip(p, q, strict=True)) == 1:
                ax.plot(*np.array([p, q]).T, color="tab:green", lw=1.2)


def plot_flights(
    run: str | Path,
    out: str | Path | None = None,
    episodes: int = 2,
    seed: int = -1,
    checkpoint: str = "",
    device: str = "",
) -> tuple[Path, Path, dict[str, np.ndarray], FlightScene]:
    """`collect_flights` then `draw_flights`; ``out`` defaults to ``RUN/figures/flights.png``.

    Returns:
        (PNG path, PDF path, trajectories, scene).
    """
    traj, scene = collect_flights(run, episodes, seed, checkpoint, device)
    png, pdf = draw_flights(traj, Path(run) / "figures" / "flights.png" if out is None else out, scene)
    return png, pdf, traj, scene


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``curiofly plot flights``."""
    parser = argparse.ArgumentParser(
        prog="curiofly plot flights",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Fly a run's deterministic policy (the Gaussian's mean; SAC: tanh of it) for K episodes\n"
        "from random spawns, scored by the task's own success rule as in curiofly eval, and draw them as\n"
        "the paper's figure 5: a top view (obstacles with their hit distance dashed, goal region, spawns,\n"
        "the path coloured by time, yaw arrows every 0.5 s, arena bounds) and a 3-D view. Each flight's\n"
        "outcome and time are in the legend. Writes PATH.png and PATH.pdf side by side.",
        epilog="Flight i is env copy i's first episode; on L2FC it starts in spawn cell i (SPEC §3, with\n"
        "the default stagger_sectors), and --seed redraws the spawn inside that cell and the obstacles.\n\n"
        "examples:\n"
        "  curiofly plot flights runs/l2fc-ppo-hcm-s0\n"
        "  curiofly plot flights runs/l2fc-ppo-hcm-s0 --episodes 3 --seed 7 --out /tmp/flights.png",
    )
    parser.add_argument("run", help="a run folder written by curiofly train")
    parser.add_argument("--episodes", type=int, default=2, metavar="K", help="flights to draw (default 2)")
    parser.add_argument(
        "--seed", type=int, default=-1, metavar="S", help="env seed; -1: curiofly eval's (run seed + 1000003)"
    )
    parser.add_argument(
        "--out", default=None, metavar="PATH.png", help="figure; PATH.pdf beside it (RUN/figures/flights.png)"
    )
    parser.add_argument("--checkpoint", default="", metavar="C", help="a checkpoint file, not the newest")
    parser.add_argument("--device", default="", help="torch device; empty: the run's")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.out is not None and Path(args.out).suffix.lower() not in (".png", ".pdf"):
        parser.error(f"--out must end in .png or .pdf, got {args.out}")
    import torch

    torch.set_num_threads(1)  # a handful of flights: one thread, the machine may be busy training
    try:
        png, pdf, traj, scene = plot_flights(args.run, args.out, args.episodes, args.seed, args.checkpoint,
                                             args.device)  # fmt: skip
    except (ValueError, FileNotFoundError) as err:
        print(f"curiofly plot flights: error: {err}", file=sys.stderr)
        return 2
    for i in range(len(traj["lengths"])):
        print(f"flight {i + 1}: {outcome_text(traj, i, scene)}")
    print(f"figure: {png}\n        {pdf}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
