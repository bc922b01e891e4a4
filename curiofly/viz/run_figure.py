"""One overview figure of a run folder: the curves a person looks at first, and where the vehicle went.

Written to ``<run>/figures/overview.png`` at the end of `curiofly train`: episode return, success and
failed-fly rates, distance to the goal and, for a curiosity run, the intrinsic reward per iteration (from
metrics.csv), plus the visitation heatmap of the last saved window (SPEC §3's grid).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

__all__ = ["plot_run_overview", "read_metric_columns"]


def read_metric_columns(metrics_csv: Path) -> dict[str, np.ndarray]:
    """A run's metrics.csv as one float array per column; empty (or unparsable) cells are NaN."""
    with metrics_csv.open() as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        keys = reader.fieldnames or []
    return {k: np.array([_number(r.get(k)) for r in rows], dtype=float) for k in keys}


def _number(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan


def plot_run_overview(run_dir: str | Path) -> Path:
    """Draw the overview figure of ``run_dir`` and return its path (written atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    metrics = run_dir / "metrics.csv"
    if not metrics.exists():
        raise ValueError(f"{run_dir} has no metrics.csv; pass a folder written by curiofly train")
    columns = read_metric_columns(metrics)
    steps = columns["env_steps"] / 1e6
    missing = np.full(steps.shape, math.nan)

    def _column(key: str) -> np.ndarray:
        return columns.get(key, missing)

    fig, axes = plt.subplots(1, 4, figsize=(18, 4))
    axes[0].plot(steps, _column("episode/return"), label="return")
    axes[0].set(title="episode return", xlabel="env steps (M)")
    r_int = _column("reward/int")
    if np.isfinite(r_int).any():  # a curiosity run: r_int per step, on its own scale
        twin = axes[0].twinx()
        twin.plot(steps, r_int, color="C3", alpha=0.7, label="r_int per step")
        twin.set_ylabel("intrinsic reward per step", color="C3")
    axes[1].plot(steps, _column("episode/success"), label="success")
    axes[1].plot(steps, _column("episode/failed_fly"), label="failed fly")
    axes[1].plot(steps, _column("episode/obstacle_hit"), label="obstacle hit")
    axes[1].set(title="rates per iteration", xlabel="env steps (M)", ylim=(-0.02, 1.02))
    axes[1].legend()
    axes[2].plot(steps, _column("episode/dist_goal"))
    axes[2].set(title="mean distance to goal (m)", xlabel="env steps (M)")
    grids = sorted((run_dir / "visitation").glob("visit_*.npz"))
    if grids:
        grid = np.load(grids[-1])
        half = float(grid["half_width"])
        counts = np.log1p(grid["counts"].T)  # counts are x-major; imshow wants rows = y
        axes[3].imshow(counts, origin="lower", extent=(-half, half, -half, half), cmap="magma")
        first, last = int(grid["first_iteration"]), int(grid["last_iteration"])
        axes[3].set(title=f"visitation, iterations {first}-{last} (log)", xlabel="x (m)", ylabel="y (m)")
    else:
        axes[3].set_axis_off()
    fig.suptitle(run_dir.name)
    fig.tight_layout()
    out = run_dir / "figures" / "overview.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=80)
    plt.close(fig)
    tmp.replace(out)
    return out
