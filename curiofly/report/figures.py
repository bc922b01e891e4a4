"""The report's figures, each as PNG and PDF: SPEC §9's five, and the rliable statistics' four.

1. reward and failed flies per iteration; 2. position errors X, Y, Z and attitude errors;
3. mean distance to the obstacles and to the goal: the seeds' mean and min-max band per arm against env
steps (`curiofly.viz.compare.plot_seed_band`); 4. visitation heatmaps over growing windows of training,
one row per arm (PPO, PPO+HCM), whole plane and centre zoom; 5. two flights of the trained PPO+HCM
policy (`curiofly.viz.flights.draw_flights`). Every arm keeps one colour in every figure, and every
legend says how many seeds a curve rests on.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from curiofly.report.collect import GridRuns, RunRecord
from curiofly.viz.compare import plot_seed_band

__all__ = [
    "CURVE_FIGURES",
    "arm_colours",
    "draw_curve_figure",
    "draw_flights_figure",
    "draw_visitation_figure",
    "save_figure",
    "steps_text",
    "style_steps_axis",
]

CURVE_FIGURES: dict[str, tuple[str, tuple[tuple[tuple[str, str], ...], ...]]] = {
    "fig1_reward_failed": (
        "Figure 1: reward and failed flies per iteration",
        ((("episode/return", "episode return"),
          ("episode/failed_fly", "failed flies (fraction of episodes)")),),
    ),
    "fig2_errors": (
        "Figure 2: position and attitude errors (episode means)",
        (
            (("episode/err_x", "|x| error (m)"), ("episode/err_y", "|y| error (m)"),
             ("episode/err_z", "|z - 1.5| error (m)")),
            (("episode/err_roll", "|roll| (rad)"), ("episode/err_pitch", "|pitch| (rad)"),
             ("episode/err_yaw", "|yaw error| (rad)")),
        ),
    ),
    "fig3_distances": (
        "Figure 3: mean distance to the obstacles and to the goal",
        ((("episode/dist_obstacles", "mean XY distance to the obstacles (m)"),
          ("episode/dist_goal", "mean distance to the goal (m)")),),
    ),
}  # fmt: skip
"""File stem -> (title, rows of (metrics.csv column, panel title))."""


def arm_colours(arms: list[str]) -> dict[str, str]:
    """One matplotlib colour per arm, the same in every figure, no two alike: the default cycle for up
    to 10 arms (C0-C9), tab20 for up to 20, evenly spaced colours of 'turbo' beyond."""
    if len(arms) <= 10:
        return {arm: f"C{i}" for i, arm in enumerate(arms)}
    from matplotlib import colormaps
    from matplotlib.colors import to_hex

    if len(arms) <= 20:
        return {arm: to_hex(colormaps["tab20"](i)) for i, arm in enumerate(arms)}
    return {arm: to_hex(colormaps["turbo"](i / (len(arms) - 1))) for i, arm in enumerate(arms)}


def save_figure(fig: Any, out_stem: Path) -> list[Path]:
    """Write ``fig`` as ``out_stem``.png (150 dpi) and .pdf, each to a temporary name then renamed."""
    import matplotlib.pyplot as plt

    out_stem.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for suffix, dpi in ((".png", 150), (".pdf", None)):
        path = out_stem.with_suffix(suffix)
        tmp = path.with_name(path.stem + ".tmp" + suffix)
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
        tmp.replace(path)
        paths.append(path)
    plt.close(fig)
    return paths


def style_steps_axis(ax: Any) -> None:
    """A grid, and readable ticks on an env-steps (M) axis at any scale (a smoke grid's 0.002 M too)."""
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 4), useMathText=True)


def steps_text(steps: float) -> str:
    """'1.23 M env steps' or '2,048 env steps'."""
    return f"{steps / 1e6:.2f} M env steps" if steps >= 1e5 else f"{steps:,.0f} env steps"


def draw_curve_figure(grid: GridRuns, stem: str, out_dir: Path, window: int) -> list[Path]:
    """One of figures 1-3 (`CURVE_FIGURES`): a panel per metric, a mean line and min-max band per arm."""
    import matplotlib.pyplot as plt

    title, rows = CURVE_FIGURES[stem]
    ncols = max(len(r) for r in rows)
    fig, axes = plt.subplots(len(rows), ncols, figsize=(5.2 * ncols, 3.9 * len(rows)), squeeze=False)
    colours = arm_colours(list(grid.arms))
    for r, row in enumerate(rows):
        for c, (key, panel) in enumerate(row):
            ax = axes[r][c]
            for arm, runs in grid.arms.items():
                group = [run.curves for run in runs if run.curves is not None]
                if group:
                    plot_seed_band(ax, group, key, window, colours[arm], arm)
            ax.set(title=panel, xlabel="env steps (M)")
            if key == "episode/failed_fly":
                ax.set_ylim(-0.02, 1.02)
            style_steps_axis(ax)
            if ax.has_data():
                ax.legend(fontsize=8)
            else:
                ax.text(0.5, 0.5, "no data (not logged by this task)", ha="center", va="center",
                        transform=ax.transAxes, color="0.4")  # fmt: skip
    fig.suptitle(f"{title}. Line: mean over seeds; band: min-max; trailing mean over {window} iterations")
    fig.tight_layout()
    return save_figure(fig, out_dir / stem)


def _cumulative_windows(runs: list[RunRecord], columns: int) -> list[tuple[np.ndarray, int, float]]:
    """Up to ``columns`` growing windows of training: (counts summed over the runs, last iteration,
    env steps), at evenly spaced visitation files that every run has."""
    files = [sorted((r.path / "visitation").glob("visit_*.npz")) for r in runs]
    files = [f for f in files if f]
    if not files:
        return []
    n = min(len(f) for f in files)
    picks = sorted({max(0, round(n * (k + 1) / columns) - 1) for k in range(columns)})
    out = []
    for pick in picks:
        total, last, steps = None, 0, 0.0
        for run_files in files:
            counts = np.stack([np.load(p)["counts"] for p in run_files[: pick + 1]]).sum(0, dtype=np.float64)
            meta = np.load(run_files[pick])
            total = counts if total is None else total + counts
            last, steps = int(meta["last_iteration"]), max(steps, float(meta["env_steps"]))
        assert total is not None
        out.append((total, last, steps))
    return out


def draw_visitation_figure(
    grid: GridRuns, arms: list[str], out_dir: Path, columns: int = 4, zoom: float = 2.5
) -> list[Path] | None:
    """Figure 4: for each arm a row of the whole plane and a row of the centre (|x|, |y| < ``zoom`` m),
    over growing windows of training (iterations 1 ... k), counts summed over the arm's seeds, log
    scale. None when no arm has a visitation grid."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    rows = []
    for arm in arms:
        windows = _cumulative_windows(grid.arms[arm], columns)
        if windows:
            rows.append((arm, len(grid.arms[arm]), windows))
    if not rows:
        return None
    half = float(
        np.load(next((grid.arms[rows[0][0]][0].path / "visitation").glob("visit_*.npz")))["half_width"]
    )
    ncols = max(len(w) for _, _, w in rows)
    fig, axes = plt.subplots(2 * len(rows), ncols, figsize=(3.3 * ncols, 3.2 * 2 * len(rows)), squeeze=False)
    image = None
    for r, (arm, seeds, windows) in enumerate(rows):
        vmax = max(float(w[0].max()) for w in windows) or 1.0
        for c in range(ncols):
            for z, extent in enumerate((half, zoom)):
                ax = axes[2 * r + z][c]
                if c >= len(windows):
                    ax.set_axis_off()
                    continue
                counts, last, steps = windows[c]
                shown = np.where(counts > 0, counts, np.nan).T  # x-major counts; imshow rows are y
                image = ax.imshow(shown, origin="lower", extent=(-half, half, -half, half), cmap="magma",
                                  norm=LogNorm(vmin=1.0, vmax=vmax), interpolation="nearest")  # fmt: skip
                ax.set(xlim=(-extent, extent), ylim=(-extent, extent), xlabel="x (m)")
                ax.plot(0, 0, marker="+", color="tab:green", ms=9, mew=1.5)
                if c == 0:
                    where = "whole plane" if z == 0 else "centre"
                    ax.set_ylabel(f"{arm} (n={seeds} seeds)\n{where}\ny (m)")
                if z == 0:
                    ax.set_title(f"iterations 1-{last}\n({steps_text(steps)})", fontsize=9)
    if image is not None:
        fig.colorbar(image, ax=axes, shrink=0.6, label="steps in the 0.1 m cell (log), summed over seeds")
    fig.suptitle("Figure 4: visitation of the XY plane over growing windows of training (+: the goal)")
    return save_figure(fig, out_dir / "fig4_visitation")


def pick_flights_run(runs: list[RunRecord]) -> RunRecord | None:
    """The run whose flights figure 5 shows: the finished one with the best final success rate (ties:
    the best return, then the lowest seed) among those that saved trajectories."""
    have = [r for r in runs if r.trajectories is not None]
    if not have:
        return None

    def rank(r: RunRecord) -> tuple[float, float, int]:
        success, ret = r.final("success_rate"), r.final("mean_return")
        return (
            -(success if math.isfinite(success) else -1.0),
            -(ret if math.isfinite(ret) else -math.inf),
            r.seed,
        )

    return min(have, key=rank)


def draw_flights_figure(grid: GridRuns, arm: str, out_dir: Path, flights: int = 2) -> list[Path] | None:
    """Figure 5: ``flights`` evaluation flights of ``arm``'s best run (`pick_flights_run`), top view and
    3-D with yaw arrows. None when no run of the arm saved trajectories."""
    from curiofly.train.config import TrainConfig, config_from_dict
    from curiofly.viz.flights import FlightScene, draw_flights

    run = pick_flights_run(grid.arms[arm])
    if run is None or run.trajectories is None:
        return None
    data = dict(np.load(run.trajectories))
    k = min(flights, int(data["positions"].shape[0]))
    traj = {key: (v[:k] if key != "goal" and np.ndim(v) > 0 else v) for key, v in data.items()}
    cfg = config_from_dict(TrainConfig, run.config)
    success = run.final("success_rate")
    label = (
        f"Figure 5: {arm} seed {run.seed} (best final success of {len(grid.arms[arm])} seeds: "
        f"{100 * success:.0f} %), iteration {run.iteration}; first {k} flights of its final evaluation"
    )
    png, pdf = draw_flights(traj, out_dir / "fig5_flights.png", FlightScene.from_config(cfg, label))
    return [png, pdf]
