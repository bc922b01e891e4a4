"""Curves of several runs side by side, grouped by algorithm: the seeds' mean with their min-max band.

SPEC §9 reports every curve as min, mean and max across seeds against training progress. Runs are read
from their folders (config.json for the algorithm and seed, metrics.csv for the curves); runs of one
algorithm are cut to the shortest of them, so every point of a band has all its seeds.

    curiofly plot compare runs/l2fc-ppo-s0 runs/l2fc-ppo-s1 runs/l2fc-ppo-hcm-s0 runs/l2fc-ppo-hcm-s1
    curiofly plot compare runs/* --out figures/ppo-vs-hcm.png --smooth 10
"""

from __future__ import annotations

import json
import math
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from curiofly.cli_parser import OneLineErrorParser
from curiofly.viz.run_figure import read_metric_columns

__all__ = [
    "PANELS",
    "RunCurves",
    "final_window_means",
    "load_run",
    "main",
    "plot_comparison",
    "plot_seed_band",
    "smooth",
]

PANELS: tuple[tuple[str, str], ...] = (
    ("episode/return", "episode return"),
    ("episode/failed_fly", "failed flies (fraction of episodes)"),
    ("episode/success", "success (fraction of episodes)"),
    ("reward/int", "intrinsic reward per step"),
)
"""(metrics.csv column, panel title) of the figure, left to right."""


@dataclass(frozen=True)
class RunCurves:
    """One run's per-iteration curves."""

    path: Path
    algo: str
    seed: int
    steps: np.ndarray  # (I,) env steps at the end of each iteration
    columns: dict[str, np.ndarray]  # metrics.csv column -> (I,) float, NaN where empty


def load_run(run_dir: str | Path) -> RunCurves:
    """Read a run folder written by ``curiofly train``."""
    path = Path(run_dir)
    config, metrics = path / "config.json", path / "metrics.csv"
    if not config.exists() or not metrics.exists():
        raise ValueError(f"{path} has no config.json and metrics.csv; pass folders written by curiofly train")
    cfg = json.loads(config.read_text())
    columns = read_metric_columns(metrics)
    if "env_steps" not in columns or not columns["env_steps"].size:
        raise ValueError(f"{metrics} has no iterations yet")
    return RunCurves(path, algo_name(cfg), int(cfg.get("seed", 0)), columns["env_steps"], columns)


def algo_name(config: dict) -> str:
    """The ``--algo`` of a run from its config.json: 'ppo', 'ppo-icm', 'ppo-hcm' or 'sac' (schema 2)."""
    algo = config.get("algo", {})
    if not isinstance(algo, dict) or "kind" not in algo:
        raise ValueError("config.json of another schema (curiofly 0.1?): no tagged 'algo' section")
    curiosity = algo.get("curiosity")
    return algo["kind"] + (f"-{curiosity['kind']}" if curiosity else "")


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over the last ``window`` finite values' slots (NaNs skipped; NaN if none)."""
    if window <= 1:
        return values
    finite = np.isfinite(values)
    sums = np.concatenate([[0.0], np.cumsum(np.where(finite, values, 0.0))])
    counts = np.concatenate([[0], np.cumsum(finite)])
    lo = np.maximum(np.arange(1, values.size + 1) - window, 0)
    hi = np.arange(1, values.size + 1)
    n = counts[hi] - counts[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (sums[hi] - sums[lo]) / np.maximum(n, 1), math.nan)


def group_by_algo(runs: list[RunCurves]) -> dict[str, list[RunCurves]]:
    """Runs per algorithm, in the order the algorithms first appear, each group sorted by seed."""
    groups: dict[str, list[RunCurves]] = {}
    for run in runs:
        groups.setdefault(run.algo, []).append(run)
    return {algo: sorted(group, key=lambda r: r.seed) for algo, group in groups.items()}


def _band(group: list[RunCurves], key: str, window: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(steps, (seeds, I) smoothed values) over the iterations all runs of the group have; None if absent."""
    if any(key not in run.columns for run in group):
        return None
    length = min(run.steps.size for run in group)
    values = np.stack([smooth(run.columns[key][:length], window) for run in group])
    if not np.isfinite(values).any():
        return None
    return group[0].steps[:length], values


def plot_seed_band(ax: Any, group: list[RunCurves], key: str, window: int, colour: str, label: str) -> bool:
    """Draw ``group``'s curve of column ``key`` on ``ax``: the seeds' mean (legend: ``label (n=seeds)``)
    and their min-max band, against env steps in millions. False (nothing drawn) where the column is
    absent or empty."""
    band = _band(group, key, window)
    if band is None:
        return False
    steps, values = band
    x = steps / 1e6
    with warnings.catch_warnings():  # 'Mean of empty slice' where no seed ended an episode
        warnings.simplefilter("ignore", RuntimeWarning)
        ax.plot(x, np.nanmean(values, 0), color=colour, label=f"{label} (n={len(group)})")
        ax.fill_between(x, np.nanmin(values, 0), np.nanmax(values, 0), color=colour, alpha=0.2)
    return True


def final_window_means(run: RunCurves, fraction: float = 0.1) -> dict[str, float]:
    """Each panel's mean over the run's last ``fraction`` of iterations (NaNs skipped)."""
    size = run.steps.size
    start = size - max(1, int(round(size * fraction)))
    out = {"env_steps": float(run.steps[-1]), "wall_s": float(run.columns.get("wall_s", [math.nan])[-1])}
    for key, _ in PANELS:
        column = run.columns.get(key)
        tail = column[start:] if column is not None else np.array([])
        out[key] = float(np.nanmean(tail)) if np.isfinite(tail).any() else math.nan
    return out


def plot_comparison(run_dirs: list[str | Path], out: str | Path, window: int = 5) -> tuple[Path, dict]:
    """Draw the comparison of ``run_dirs`` to ``out`` (PNG, atomically); also write ``out`` .json.

    Returns the figure path and the summary: per algorithm, per seed, the means of the last 10 % of
    iterations (the same numbers go to the JSON file next to the figure).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [load_run(d) for d in run_dirs]
    groups = group_by_algo(runs)
    # A panel no run has data for (the intrinsic reward of runs without curiosity) is left out.
    panels = [(k, t) for k, t in PANELS if any(_band(g, k, 1) is not None for g in groups.values())]
    if not panels:
        raise ValueError("no run has ended an episode yet: nothing to plot")
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4), squeeze=False)
    for ax, (key, title) in zip(axes[0], panels, strict=True):
        for i, (algo, group) in enumerate(groups.items()):
            plot_seed_band(ax, group, key, window, f"C{i}", algo)
        ax.set(title=title, xlabel="env steps (M)")
        ax.legend()
    fig.suptitle(f"mean over seeds, band = min-max; trailing mean over {window} iterations")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".tmp" + out.suffix)
    fig.savefig(tmp, dpi=80)
    plt.close(fig)
    tmp.replace(out)
    summary = {
        algo: {str(run.path): {"seed": run.seed, **final_window_means(run)} for run in group}
        for algo, group in groups.items()
    }
    summary_path = out.with_suffix(".json")
    tmp_json = summary_path.with_name(summary_path.name + ".tmp")
    tmp_json.write_text(json.dumps(summary, indent=2))
    tmp_json.replace(summary_path)
    return out, summary


def _table(summary: dict) -> str:
    head = ["algo", "seed", "env steps", "return", "failed fly", "success", "r_int/step"]
    lines = ["  ".join(f"{h:>11}" for h in head)]
    for algo, runs in summary.items():
        for stats in runs.values():
            cells = [algo, str(stats["seed"]), f"{stats['env_steps'] / 1e6:.2f}M"]
            cells += [f"{stats[k]:.4g}" for k, _ in PANELS]
            lines.append("  ".join(f"{c:>11}" for c in cells))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``curiofly plot compare``."""
    parser = OneLineErrorParser(
        prog="curiofly plot compare",
        description="Plot runs side by side, grouped by algorithm (mean over seeds, min-max band), and "
        "print each run's means over its last 10% of iterations.",
    )
    parser.add_argument("runs", nargs="+", help="run folders written by curiofly train")
    parser.add_argument("--out", default="compare.png", help="figure path (a .json summary goes beside it)")
    parser.add_argument("--smooth", type=int, default=5, help="trailing mean over this many iterations")
    args = parser.parse_or_status(argv)
    if isinstance(args, int):
        return args
    if args.smooth < 1:
        parser.error(f"--smooth must be >= 1, got {args.smooth}")
    try:
        path, summary = plot_comparison(args.runs, args.out, args.smooth)
    except ValueError as err:
        print(f"curiofly plot compare: error: {err}", file=sys.stderr)
        return 2
    print(_table(summary))
    print(f"figure: {path}\nsummary: {path.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
