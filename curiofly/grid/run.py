"""``curiofly grid SPEC``: every (arm, seed) of a spec as an ordinary run folder, resumably.

    curiofly grid experiments/smoke.toml                       # local processes, one per core
    curiofly grid experiments/paper.toml --out /shared/paper --backend ray --address auto
    curiofly grid experiments/paper.toml --dry-run             # the cells and their states only

The grid folder holds ``<arm>/s<seed>/`` run folders, ``spec.toml`` (the spec of the last invocation),
``grid.json`` (its arms and cells, read by ``curiofly report``), ``grid.jsonl`` (one line per cell
outcome, every invocation) and ``logs/<arm>-s<seed>.log``. Rerunning the same command skips finished
cells and resumes interrupted ones; a cell whose folder holds another config than the spec's is
reported (stale) and left alone. Exit status: 0 when every cell is finished, 1 when any failed or is
stale, 2 for a bad spec or option, 130 after Ctrl-C.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import NamedTuple

from curiofly.cli_parser import OneLineErrorParser
from curiofly.grid.backends import default_workers, run_local, run_ray
from curiofly.grid.cell import CellOutcome, CellStatus, cell_status
from curiofly.grid.progress import GridProgress
from curiofly.grid.spec import Cell, GridSpec, SpecError, load_spec
from curiofly.train.checkpoint import atomic_write_text

__all__ = ["GridResult", "main", "run_grid", "write_grid_files"]

BACKENDS = ("local", "ray")


class GridResult(NamedTuple):
    """One invocation: the state of every cell before it, and the outcome of each cell it ran."""

    statuses: dict[str, CellStatus]
    outcomes: dict[str, CellOutcome]

    @property
    def failed(self) -> list[str]:
        """Cells that failed, were stale or were interrupted."""
        bad = [k for k, o in self.outcomes.items() if o.action in ("failed", "interrupted")]
        return bad + [k for k, s in self.statuses.items() if s.state == "stale"]


def write_grid_files(spec: GridSpec, grid_dir: Path, cells: list[Cell]) -> None:
    """spec.toml and grid.json of the grid folder (what ``curiofly report`` reads of the spec)."""
    grid_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(grid_dir / "spec.toml", spec.path.read_text())
    arms = [
        {
            "name": a.name, "algo": a.algo, "preset": a.preset, "task": a.task, "seeds": list(a.seeds),
            "budget": {"steps": a.steps, "wall_s": a.wall_s},
            "eval_episodes": a.eval_episodes, "eval_seed": a.eval_seed, "description": a.description,
        }
        for a in spec.arms
    ]  # fmt: skip
    info = {
        "name": spec.name,
        "description": spec.description,
        "spec": str(spec.path),
        "arms": arms,
        "cells": [{"arm": c.arm.name, "seed": c.seed, "run_dir": f"{c.arm.name}/s{c.seed}"} for c in cells],
    }
    atomic_write_text(grid_dir / "grid.json", json.dumps(info, indent=1) + "\n")


def _record(grid_dir: Path, outcome: CellOutcome) -> None:
    line = {"time": time.strftime("%Y-%m-%dT%H:%M:%S"), **outcome._asdict()}
    with open(grid_dir / "grid.jsonl", "a") as f:
        f.write(json.dumps(line) + "\n")


def run_grid(
    spec: GridSpec,
    grid_dir: str | Path,
    backend: str = "local",
    workers: int | None = None,
    address: str = "",
    progress: bool = True,
) -> GridResult:
    """Bring every cell of ``spec`` under ``grid_dir`` to finished (see the module docstring).

    Args:
        spec: the validated spec (`load_spec`).
        grid_dir: the grid folder (created).
        backend: 'local' (worker processes) or 'ray'.
        workers: cells at once; None: local = cores / threads, ray = as the cluster's resources allow.
        address: Ray only: the cluster ('auto': the one on this node); empty: a Ray instance already
            initialised in this process, or a local one started here.
        progress: draw the progress bar on stderr.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    root = Path(grid_dir).resolve()
    cells = spec.cells(root)
    write_grid_files(spec, root, cells)
    statuses = {c.key: cell_status(c) for c in cells}
    todo = [c for c in cells if statuses[c.key].state not in ("finished", "stale")]
    done = {k for k, s in statuses.items() if s.state == "finished"}
    bar = GridProgress(cells, done, progress)
    for key, status in statuses.items():
        if status.state == "stale":
            bar.finish(key, failed=True)
    outcomes: dict[str, CellOutcome] = {}

    def on_outcome(outcome: CellOutcome) -> None:
        outcomes[outcome.key] = outcome
        _record(root, outcome)
        bar.finish(outcome.key, failed=outcome.action in ("failed", "interrupted"))
        if outcome.action in ("failed", "interrupted"):
            bar.bar.write(f"curiofly grid: {outcome.key} {outcome.action}: {outcome.detail}", file=sys.stderr)

    try:
        if todo:
            threads = max(c.arm.threads for c in todo)
            if backend == "local":
                run_local(todo, root, workers or default_workers(threads), on_outcome, bar.refresh)
            else:
                run_ray(todo, root, workers, address, on_outcome, bar.refresh)
    finally:
        bar.close()
    return GridResult(statuses, outcomes)


def _summary(spec: GridSpec, root: Path, result: GridResult) -> str:
    lines = [f"grid {spec.name}: {root}"]
    for key, status in result.statuses.items():
        outcome = result.outcomes.get(key)
        if outcome is not None:
            what = f"{outcome.action} {outcome.detail}".strip()
            lines.append(f"  {key:<24} {what}  ({outcome.wall_s / 60:.1f} min)")
        elif status.state == "stale":
            lines.append(f"  {key:<24} stale: {status.detail}")
        else:
            lines.append(f"  {key:<24} {status.state} ({status.detail})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``curiofly grid``."""
    parser = OneLineErrorParser(
        prog="curiofly grid",
        description="Run every (arm, seed) of an experiment spec as a run folder; rerun to continue.",
    )
    parser.add_argument("spec", help="the experiment spec (TOML; see docs/grid.md)")
    parser.add_argument("--out", default="", help="grid folder (default: runs/<spec file's stem>)")
    parser.add_argument("--backend", choices=BACKENDS, default="local", help="local processes or Ray tasks")
    parser.add_argument("--workers", type=int, default=0, help="cells at once (default: cores / threads)")
    parser.add_argument(
        "--address", default="", help="Ray: the cluster, e.g. 'auto' (default: start one here)"
    )
    parser.add_argument(
        "--dry-run", action="store_true", help="list the cells and their states; train nothing"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_or_status(argv)
    if isinstance(args, int):
        return args
    if args.workers < 0:
        print(f"curiofly grid: error: --workers must be >= 1, got {args.workers}", file=sys.stderr)
        return 2
    if args.address and args.backend != "ray":
        print("curiofly grid: error: --address is for --backend ray", file=sys.stderr)
        return 2
    try:
        spec = load_spec(args.spec)
    except SpecError as err:
        print(f"curiofly grid: error: {err}", file=sys.stderr)
        return 2
    if args.backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            print(
                "curiofly grid: error: --backend ray needs Ray: pip install 'curiofly[grid]'", file=sys.stderr
            )
            return 2
    root = Path(args.out or Path("runs") / spec.path.stem).resolve()
    if args.dry_run:
        cells = spec.cells(root)
        statuses = {c.key: cell_status(c) for c in cells}
        print(_summary(spec, root, GridResult(statuses, {})))
        return 0
    try:
        result = run_grid(spec, root, args.backend, args.workers or None, args.address, not args.no_progress)
    except KeyboardInterrupt:
        print(f"\ncuriofly grid: interrupted; rerun the same command to continue ({root})", file=sys.stderr)
        return 130
    print(_summary(spec, root, result))
    if result.failed:
        print(
            f"curiofly grid: {len(result.failed)} cell(s) not finished: {', '.join(result.failed)}",
            file=sys.stderr,
        )
        return 1
    print(f"report: curiofly report {root}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
