"""Flights of a policy as an animation (GIF, MP4) or a still (PNG): what ``curiofly play`` draws.

Three panels: the top view and the 3-D view (obstacles as cylinders, the goal region, the path flown so
far, the vehicle with its heading arrow, and heading ticks every 0.5 s along the path), and below them a
time axis: each flight's distance to the goal against time, with the current time as a cursor and each
flight's end marked (star: success, cross: crash, dot: timeout). All flights run on one clock; a flight
that ended stays at its last position. The geometry comes from `curiofly.viz.flights` (the same scene,
limits, cylinders and outcome texts as ``curiofly plot flights``); the trajectories are
``EvalResult.trajectories`` (`curiofly.train.flights.collect_flights` flies them).

The animation is subsampled to at most ``max_frames`` frames (default 120 at 15 frames/s: a flight of
up to 30 s plays in 8 s), so a default GIF is a few MB and renders in well under a minute; a PNG is the
last frame (whole flights).
"""

from __future__ import annotations

import itertools
import math
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from curiofly.viz.flights import (
    _COLOURS,
    _MARKERS,
    FlightScene,
    _arrows,
    _box3d,
    _cylinder3d,
    _end_style,
    _limits,
    outcome_text,
)

__all__ = ["FORMATS", "check_out", "frame_indices", "render_flights"]

FORMATS = (".gif", ".mp4", ".png")


def check_out(out: str | Path) -> Path:
    """``out`` as a Path, once its suffix is one of `FORMATS` and (for .mp4) ffmpeg is on PATH.

    Raises:
        ValueError: another suffix, or .mp4 without ffmpeg.
    """
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"--out must end in {', '.join(FORMATS)}, got {out}")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise ValueError(f"--out {out}: MP4 needs ffmpeg on PATH, which is not installed here; "
                         f"write a GIF instead (--out {out.with_suffix('.gif')})")  # fmt: skip
    return out


def frame_indices(length: int, max_frames: int, hold: int = 0) -> np.ndarray:
    """Sample indices of the frames: at most ``max_frames`` evenly spaced over ``length`` samples, the
    first and the last included, then the last repeated ``hold`` times (a pause at the end of a loop).

    >>> frame_indices(1001, 5).tolist()
    [0, 250, 500, 750, 1000]
    >>> frame_indices(3, 10, hold=2).tolist()
    [0, 1, 2, 2, 2]
    """
    if length < 1 or max_frames < 1:
        raise ValueError(f"length and max_frames must be >= 1, got {length}, {max_frames}")
    n = min(length, max_frames)
    idx = np.unique(np.linspace(0, length - 1, n).round().astype(np.int64))
    return np.concatenate([idx, np.full(hold, length - 1, dtype=np.int64)])


def render_flights(
    traj: dict[str, np.ndarray],
    out: str | Path,
    scene: FlightScene | None = None,
    fps: int = 15,
    max_frames: int = 120,
    dpi: int = 96,
) -> Path:
    """Draw ``traj``'s flights to ``out``: .gif / .mp4 an animation, .png the last frame.

    The file is written under a temporary name and renamed, never left half-written.

    Args:
        traj: ``EvalResult.trajectories`` (positions (k, L, 3), yaw (k, L), obstacles (k, 3, 2),
            lengths (k,), goal (3,), success / crashed / obstacle_hit (k,)).
        out: ``PATH.gif``, ``PATH.mp4`` (needs ffmpeg) or ``PATH.png``.
        scene: task geometry and time step (default: SPEC's L2FC at 100 Hz).
        fps: frames per second of the animation.
        max_frames: frames of the animation at most (before a one-second pause on the last frame).
        dpi: resolution of the animation (the figure is 10 x 7.6 inches; a PNG gets at least 120).

    Returns:
        The path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = check_out(out)
    scene = FlightScene() if scene is None else scene
    suffix = out.suffix.lower()
    tmp = out.with_name(out.stem + ".tmp" + out.suffix)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure = _Figure(traj, scene, animated=suffix != ".png")
    try:
        if suffix == ".png":
            figure.update(int(figure.lengths.max()) - 1)
            figure.fig.savefig(tmp, dpi=max(dpi, 120))
        else:
            steps = frame_indices(int(figure.lengths.max()), max_frames, hold=fps)
            if suffix == ".gif":
                _write_gif(figure.frames(steps, dpi), tmp, fps)
            else:
                _write_mp4(figure.frames(steps, dpi), tmp, fps)
        tmp.replace(out)
    finally:
        plt.close(figure.fig)
        if tmp.exists():
            tmp.unlink()
    return out


def _write_gif(frames: Iterator[np.ndarray], path: Path, fps: int) -> None:
    """RGBA frames (H, W, 4) uint8 -> a looping GIF (Pillow) with one palette for all frames, taken from
    the first (the whole scene is in it: every colour but antialiased mixes), without dithering: no
    flicker between frames and flat areas that compress well."""
    from PIL import Image

    first = Image.fromarray(next(frames)[..., :3])
    palette = first.quantize(colors=128, method=Image.Quantize.MEDIANCUT)
    images = [first.quantize(palette=palette, dither=Image.Dither.NONE)]
    images += [
        Image.fromarray(f[..., :3]).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames
    ]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps),
                   loop=0)  # fmt: skip


def _write_mp4(frames: Iterator[np.ndarray], path: Path, fps: int) -> None:
    """RGBA frames (H, W, 4) uint8 -> H.264 MP4 through ffmpeg (raw frames on its stdin)."""
    first = next(frames)
    height, width = first.shape[:2]
    raw = ["-f", "rawvideo", "-pix_fmt", "rgba", "-s", f"{width}x{height}", "-r", str(fps), "-i", "-"]
    # H.264 in yuv420p (what every player takes) wants even sides: pad by a pixel where needed
    h264 = ["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-f", "mp4"]
    cmd = ["ffmpeg", "-y", "-loglevel", "error", *raw, *h264, str(path)]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdin is not None
    try:
        for frame in itertools.chain([first], frames):
            proc.stdin.write(np.ascontiguousarray(frame).tobytes())
    finally:
        proc.stdin.close()
        err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
        code = proc.wait()
    if code != 0:
        raise RuntimeError(f"ffmpeg failed (exit {code}): {err.strip()[:500]}")


class _Figure:
    """The three panels: the static scene drawn once, the moving artists (``animated``: drawn on a copy
    of that background per frame, so a frame costs the moving parts only) updated by `update`."""

    def __init__(self, traj: dict[str, np.ndarray], scene: FlightScene, animated: bool) -> None:
        import matplotlib.pyplot as plt
        from matplotlib.collections import LineCollection
        from matplotlib.lines import Line2D
        from matplotlib.patches import Circle, Rectangle
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        k = int(traj["positions"].shape[0])
        if k < 1:
            raise ValueError("render_flights: the trajectories dict holds no flight")
        self.scene = scene
        self.lengths = np.asarray(traj["lengths"], dtype=np.int64)
        self.moving: list[Any] = []  # the artists `update` changes, in drawing order
        goal = np.asarray(traj["goal"], dtype=np.float64)
        low, high = _limits(traj, scene)
        span = float(max(high[0] - low[0], high[1] - low[1]))
        self.whisker = 0.035 * span  # heading tick length, m
        self.every = max(1, int(round(scene.arrow_every_s / scene.dt)))
        t_max = max(float((self.lengths.max() - 1) * scene.dt), scene.dt)
        hw, hh = scene.goal_half_width, scene.goal_half_height
        reach = scene.obstacle_radius + scene.collision_radius
        z_top = max(float(high[2]), goal[2] + hh + 0.5)

        def moving(artist: Any) -> Any:
            artist.set_animated(animated)
            self.moving.append(artist)
            return artist

        plt.rcParams.update({"font.size": 9, "axes.titlesize": 10})
        fig = self.fig = plt.figure(figsize=(10.0, 7.6))
        rows = math.ceil((k + 3) / 3)  # legend rows under the figure
        grid = fig.add_gridspec(2, 2, height_ratios=(1.0, 0.28), width_ratios=(1.0, 1.2), hspace=0.28,
                                wspace=0.1, left=0.07, right=0.95, top=0.9,
                                bottom=0.08 + 0.03 * rows)  # fmt: skip
        top = fig.add_subplot(grid[0, 0])
        ax3 = fig.add_subplot(grid[0, 1], projection="3d")
        clock = fig.add_subplot(grid[1, :])

        a = scene.arena_half_width
        top.add_patch(Rectangle((-a, -a), 2 * a, 2 * a, fill=False, lw=1.4, ec="k", zorder=1))
        top.add_patch(Rectangle((goal[0] - hw, goal[1] - hw), 2 * hw, 2 * hw, fc="tab:green", alpha=0.3,
                                ec="tab:green", lw=1.2, zorder=2))  # fmt: skip
        _box3d(ax3, goal, hw, hh)

        self.flights: list[dict[str, Any]] = []
        handles: list[Any] = []
        dist_max = 1.0
        for i in range(k):
            n = int(self.lengths[i])
            pos = np.asarray(traj["positions"][i, :n], dtype=np.float64)
            colour = _COLOURS[i % len(_COLOURS)] if k > 1 else "tab:blue"
            marker = _MARKERS[i % len(_MARKERS)]
            for ox, oy in np.asarray(traj["obstacles"][i], dtype=np.float64):
                if math.isfinite(ox) and math.isfinite(oy):
                    top.add_patch(
                        Circle((ox, oy), scene.obstacle_radius, fc=colour, ec="k", lw=0.7, zorder=3)
                    )
                    top.add_patch(Circle((ox, oy), reach, fill=False, ec=colour, ls="--", lw=0.9, zorder=3))
                    _cylinder3d(ax3, ox, oy, scene.obstacle_radius, z_top, colour)
            top.plot(*pos[0, :2], marker=marker, ms=8, mfc=colour, mec="k", zorder=7)
            ax3.plot(*pos[0, :, None], marker=marker, ms=6, mfc=colour, mec="k")
            dist = np.linalg.norm(pos - goal, axis=-1)
            dist_max = max(dist_max, float(dist.max()))
            clock.plot(np.arange(n) * scene.dt, dist, color=colour, lw=1.3, alpha=0.9)
            ended = _end_style(
                bool(traj["success"][i]), bool(traj["crashed"][i]) or bool(traj["obstacle_hit"][i])
            )
            ticks_top = moving(LineCollection([], colors="0.15", lw=0.9, zorder=5))
            top.add_collection(ticks_top)
            ticks_3d = moving(
                Line3DCollection([pos[:1].repeat(2, 0)], colors="0.15", lw=0.8)
            )  # empty: refused
            ax3.add_collection3d(ticks_3d, autolim=False)
            self.flights.append({
                "pos": pos, "yaw": np.asarray(traj["yaw"][i, :n], dtype=np.float64), "dist": dist,
                "path_top": moving(top.plot([], [], color=colour, lw=1.8, zorder=4)[0]),
                "path_3d": moving(ax3.plot([], [], [], color=colour, lw=1.6)[0]),
                "ticks_top": ticks_top, "ticks_3d": ticks_3d,
                "arrow": moving(top.annotate("", xy=(0, 0), xytext=(0, 0), zorder=9, arrowprops=dict(
                    arrowstyle="-|>", color="k", lw=1.6, mutation_scale=12))),
                "body_top": moving(top.plot([], [], "o", ms=6, mfc=colour, mec="k", zorder=8)[0]),
                "body_3d": moving(ax3.plot([], [], [], "o", ms=5, mfc=colour, mec="k")[0]),
                "heading_3d": moving(ax3.plot([], [], [], color="k", lw=1.6)[0]),
                "end_top": moving(top.plot([], [], zorder=10, **ended)[0]),
                "end_3d": moving(ax3.plot([], [], [], **ended)[0]),
                "end_clock": moving(clock.plot([], [], zorder=5, **ended)[0]),
                "now_clock": moving(clock.plot([], [], "o", ms=5, mfc=colour, mec="k", zorder=6)[0]),
            })  # fmt: skip
            name = f"flight {i + 1}: " if k > 1 else ""
            handles.append(Line2D([], [], marker=marker, ms=7, mfc=colour, mec="k", color=colour, lw=1.8,
                                  label=name + outcome_text(traj, i, scene)))  # fmt: skip

        top.set(
            xlim=(low[0], high[0]), ylim=(low[1], high[1]), xlabel="x (m)", ylabel="y (m)", title="top view"
        )
        top.set_aspect("equal", adjustable="box")
        top.grid(True, lw=0.4, alpha=0.5)
        ax3.set(xlim=(low[0], high[0]), ylim=(low[1], high[1]), zlim=(0.0, z_top), xlabel="x (m)",
                ylabel="y (m)", zlabel="z (m)")  # fmt: skip
        ax3.set_title("3-D view", pad=0)
        dx, dy = high[0] - low[0], high[1] - low[1]
        ax3.set_box_aspect((dx, dy, max(z_top, 0.45 * max(dx, dy))), zoom=0.95)
        ax3.view_init(elev=28, azim=-60)
        clock.set(xlim=(0.0, t_max * 1.01), ylim=(0.0, dist_max * 1.08), xlabel="time since spawn (s)",
                  ylabel="distance to goal (m)")  # fmt: skip
        clock.grid(True, lw=0.4, alpha=0.5)
        self.cursor = moving(clock.axvline(0.0, color="k", lw=1.0))
        handles += [
            Line2D([], [], color="0.15", lw=0.9, label=f"heading, every {scene.arrow_every_s:g} s"),
            Line2D([], [], color="0.35", ls="--", lw=0.9, label=f"obstacle hit distance ({reach:.2f} m)"),
            Line2D([], [], ls="none", marker="s", ms=9, mfc="tab:green", mec="tab:green", alpha=0.5,
                   label="goal region"),
        ]  # fmt: skip
        fig.legend(handles=handles, loc="lower center", ncol=min(3, len(handles)), fontsize=8, frameon=False)
        self.label = scene.label
        self.title = moving(fig.suptitle(scene.label, fontsize=10))

    def update(self, step: int) -> None:
        """Show every flight at sample ``step`` (a flight that ended stays at its last sample)."""
        dt = self.scene.dt
        for f in self.flights:
            n = len(f["pos"])
            j = min(step, n - 1)
            pos, yaw = f["pos"][: j + 1], f["yaw"][: j + 1]
            f["path_top"].set_data(pos[:, 0], pos[:, 1])
            f["path_3d"].set_data_3d(pos[:, 0], pos[:, 1], pos[:, 2])
            at, head = _arrows(pos, yaw, self.every)
            tip = at[:, :2] + head * self.whisker
            f["ticks_top"].set_segments(list(np.stack([at[:, :2], tip], 1)))
            f["ticks_3d"].set_segments(list(np.stack([at, np.concatenate([tip, at[:, 2:]], -1)], 1)))
            p, psi = pos[-1], float(yaw[-1]) if math.isfinite(float(yaw[-1])) else 0.0
            front = p[:2] + 2.2 * self.whisker * np.array([math.cos(psi), math.sin(psi)])
            f["arrow"].xy, f["arrow"].xyann = (float(front[0]), float(front[1])), (float(p[0]), float(p[1]))
            f["body_top"].set_data([p[0]], [p[1]])
            f["body_3d"].set_data_3d([p[0]], [p[1]], [p[2]])
            f["heading_3d"].set_data_3d([p[0], front[0]], [p[1], front[1]], [p[2], p[2]])
            ended = j == n - 1
            f["end_top"].set_data([p[0]] if ended else [], [p[1]] if ended else [])
            f["end_3d"].set_data_3d([p[0]] if ended else [], [p[1]] if ended else [], [p[2]] if ended else [])
            f["end_clock"].set_data([j * dt] if ended else [], [f["dist"][j]] if ended else [])
            f["now_clock"].set_data([] if ended else [j * dt], [] if ended else [f["dist"][j]])
        t = min(step, int(self.lengths.max()) - 1) * dt
        self.cursor.set_xdata([t, t])
        self.title.set_text(f"{self.label}\nt = {t:5.1f} s" if self.label else f"t = {t:5.1f} s")

    def frames(self, steps: np.ndarray, dpi: int) -> Iterator[np.ndarray]:
        """RGBA frames (H, W, 4) uint8 at ``steps``: the static scene is drawn once, then each frame
        restores it and draws the moving artists on top (3-D ones projected with the fixed view)."""
        self.fig.set_dpi(dpi)
        canvas: Any = self.fig.canvas  # Agg (render_flights selects it): copy_from_bbox, buffer_rgba
        canvas.draw()  # everything but the moving artists; sets the 3-D projection
        background = canvas.copy_from_bbox(self.fig.bbox)
        frame, previous = None, None
        for step in steps:
            if frame is not None and step == previous:  # the pause at the end: the same frame again
                yield frame
                continue
            previous = step
            canvas.restore_region(background)
            self.update(int(step))
            for artist in self.moving:
                if hasattr(artist, "do_3d_projection"):
                    artist.do_3d_projection()
                self.fig.draw_artist(artist)
            frame = np.asarray(canvas.buffer_rgba()).copy()
            yield frame
