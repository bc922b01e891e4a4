"""What a report reads of a grid folder: per arm, its runs' curves, final evaluations and flights.

A grid folder is ``GRID_DIR/<arm>/s<seed>/`` run folders (``curiofly grid`` also writes grid.json, whose
arm order the report keeps; without it, arms are sorted by name). A run counts as finished when the
final evaluation of its newest checkpoint exists (`curiofly.grid.cell.eval_tag`); unfinished runs still
draw their curves, but take no part in the final-score statistics, and the report lists them.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from curiofly.grid.cell import CELL_RECORD, eval_tag, results_iteration
from curiofly.train.checkpoint import read_json
from curiofly.viz.compare import RunCurves, load_run

__all__ = ["GridRuns", "RunRecord", "load_grid"]


@dataclass(frozen=True)
class RunRecord:
    """One run folder of a grid."""

    arm: str
    seed: int
    path: Path
    config: dict[str, Any]  # config.json
    curves: RunCurves | None  # None: no iteration logged yet
    final_eval: dict[str, Any] | None  # the final evaluation (None: not finished)
    trajectories: Path | None  # that evaluation's trajectories_<tag>.npz, if saved
    iteration: int  # newest checkpoint's iteration, or the final evaluation's without one (0: none)

    @property
    def finished(self) -> bool:
        """Whether the final evaluation of the newest checkpoint exists."""
        return self.final_eval is not None

    def final(self, key: str) -> float:
        """A number of the final evaluation (NaN if absent or unfinished)."""
        value = (self.final_eval or {}).get(key)
        return float(value) if isinstance(value, (int, float)) else math.nan


@dataclass(frozen=True)
class GridRuns:
    """The runs of a grid by arm, in the grid's arm order."""

    root: Path
    name: str
    arms: dict[str, list[RunRecord]]

    def finished(self, arm: str) -> list[RunRecord]:
        """The finished runs of ``arm``."""
        return [r for r in self.arms[arm] if r.finished]


def _load_run(arm: str, path: Path) -> RunRecord:
    config = read_json(path / "config.json")
    record = read_json(path / CELL_RECORD) if (path / CELL_RECORD).exists() else {}
    episodes = int(record.get("eval_episodes") or config.get("output", {}).get("eval_episodes", 0))
    iteration = results_iteration(path, episodes, record.get("eval_seed"))
    final_eval, trajectories = None, None
    if iteration:
        tag = eval_tag(iteration, episodes, record.get("eval_seed"))
        eval_file = path / "eval" / f"eval_{tag}.json"
        if eval_file.exists():
            final_eval = read_json(eval_file)
            npz = path / "eval" / f"trajectories_{tag}.npz"
            trajectories = npz if npz.exists() else None
    try:
        curves: RunCurves | None = load_run(path)
    except ValueError:  # no iteration logged yet
        curves = None
    return RunRecord(
        arm, int(config.get("seed", 0)), path, config, curves, final_eval, trajectories, iteration
    )


def load_grid(grid_dir: str | Path) -> GridRuns:
    """Read every run folder ``GRID_DIR/<arm>/s<seed>/``.

    Raises:
        ValueError: when ``grid_dir`` holds no run folder.
    """
    root = Path(grid_dir)
    if not root.is_dir():
        raise ValueError(f"{root} is not a folder; pass a grid folder written by curiofly grid")
    order: list[str] = []
    name = root.name
    if (root / "grid.json").exists():
        info = json.loads((root / "grid.json").read_text())
        order = [a["name"] for a in info.get("arms", [])]
        name = info.get("name", name)
    found: dict[str, list[Path]] = {}
    for config in sorted(root.glob("*/s*/config.json")):
        found.setdefault(config.parent.parent.name, []).append(config.parent)
    if not found:
        raise ValueError(f"{root} holds no run folder <arm>/s<seed>/config.json; run curiofly grid first")
    arms = [a for a in order if a in found] + sorted(a for a in found if a not in order)
    runs = {a: sorted((_load_run(a, p) for p in found[a]), key=lambda r: r.seed) for a in arms}
    return GridRuns(root, name, runs)
