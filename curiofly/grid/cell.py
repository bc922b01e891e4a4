"""One (arm, seed) cell of a grid: where its run folder stands, and the work that completes it.

A cell is an ordinary run folder ``GRID_DIR/<arm>/s<seed>/`` written by `curiofly.train.runner.train`.
Its state is read from that folder's files alone (so any process on any node reads the same answer):

- ``new``: no config.json yet: train from scratch;
- ``unstarted``: config.json but no checkpoint (killed before the first one): nothing to keep; the
  folder is cleared and the cell trains from scratch;
- ``interrupted``: a checkpoint short of the budget, or the last one without its final evaluation:
  resume from the newest checkpoint (``cfg.resume``);
- ``trained``: trained and evaluated by the run, but the spec's own ``eval_seed`` evaluation is missing:
  evaluate only;
- ``finished``: the final evaluation of the newest checkpoint exists (and the budget is reached). A
  finished cell stays finished when its ``checkpoints/`` folder is deleted (to keep a grid's results
  without its training state, e.g. to carry them to another machine): its final evaluation file names
  the iteration (`results_iteration`);
- ``stale``: the folder's config (or the grid's record of the cell) differs from the spec's cell: the
  grid never mixes two configurations in one cell; the message lists the differences.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import sys
import time
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

from curiofly.grid.spec import Cell, dotted
from curiofly.train.checkpoint import atomic_write_text, latest_checkpoint, read_json
from curiofly.train.config import config_to_dict

__all__ = [
    "CELL_RECORD",
    "CellOutcome",
    "CellStatus",
    "cell_record",
    "cell_status",
    "eval_tag",
    "final_eval_path",
    "results_iteration",
    "run_cell",
]

CELL_RECORD = "grid_cell.json"
"""The grid's record in each run folder: arm, seed, and what config.json cannot say (the two-head
control, the spec's evaluation seed)."""
RUNTIME_FIELDS = (
    "out", "name", "resume", "threads", "update_threads", "curiosity_threads", "device", "output.progress",
)  # fmt: skip
"""config.json fields that say where and how a cell runs, not what it trains: a grid moved to another
path, or resumed with more threads or on another device, is the same experiment."""


class CellStatus(NamedTuple):
    """Where a cell's run folder stands."""

    state: str  # new | unstarted | interrupted | trained | finished | stale
    detail: str  # a line for people: the checkpoint, or the differences of a stale cell
    iteration: int  # the newest checkpoint's iteration (0: none)


class CellOutcome(NamedTuple):
    """What a worker did with a cell (picklable: it travels back from processes and Ray tasks)."""

    key: str
    action: str  # trained | resumed | evaluated | skipped | failed | interrupted
    wall_s: float
    detail: str = ""  # resumed: 'from iteration k'; failed: the error's last line


def cell_record(cell: Cell) -> dict[str, Any]:
    """What the grid writes to ``CELL_RECORD`` and compares on a rerun."""
    return {
        "arm": cell.arm.name,
        "seed": cell.seed,
        "algo": cell.arm.algo,
        "eval_seed": cell.arm.eval_seed,
        "eval_episodes": cell.arm.eval_episodes,
    }


def eval_tag(iteration: int, episodes: int, eval_seed: int | None) -> str:
    """The name part of a cell's final evaluation files (eval_<tag>.json, trajectories_<tag>.npz): the
    run's own end-of-training evaluation, or with the spec's ``eval_seed`` the one
    `curiofly.train.evaluate.evaluate_run` names for that seed."""
    tag = f"{iteration:07d}"
    return tag if eval_seed is None else f"{tag}-{episodes}ep-seed{eval_seed}"


def final_eval_path(cell: Cell, iteration: int) -> Path:
    """The cell's final evaluation file for checkpoint ``iteration`` (`eval_tag`)."""
    tag = eval_tag(iteration, cell.arm.eval_episodes, cell.arm.eval_seed)
    return cell.run_dir / "eval" / f"eval_{tag}.json"


def results_iteration(run: Path, episodes: int, eval_seed: int | None) -> int:
    """The iteration a run folder's results stand at: its newest checkpoint's; where there is no
    checkpoint, the newest final evaluation's (``eval_<eval_tag>.json`` for ``episodes`` at
    ``eval_seed``); 0 if neither exists."""
    ckpt = latest_checkpoint(run)
    if ckpt is not None:
        return int(ckpt.stem.split("_")[1])
    suffix = eval_tag(0, episodes, eval_seed)[7:]  # what follows the 7-digit iteration
    found = [
        int(p.stem[5:12])
        for p in (run / "eval").glob("eval_*.json")
        if p.stem[12:] == suffix and p.stem[5:12].isdigit()
    ]
    return max(found, default=0)


def _differences(saved: dict[str, Any], wanted: dict[str, Any]) -> list[str]:
    a, b = dotted(saved), dotted(wanted)
    keys = [k for k in dict.fromkeys([*b, *a]) if k not in RUNTIME_FIELDS and a.get(k) != b.get(k)]
    return [f"{k} (run: {a.get(k, '<absent>')!r}, spec: {b.get(k, '<absent>')!r})" for k in keys]


def _budget_reached(cell: Cell, iteration: int) -> bool:
    if cell.config.max_wall_s > 0:
        return True  # a wall-clock run ends when its time is up: its final evaluation says it ended
    return iteration >= cell.config.num_iterations


def cell_status(cell: Cell) -> CellStatus:
    """The state of ``cell``'s run folder (see the module docstring)."""
    run = cell.run_dir
    if not (run / "config.json").exists():
        return CellStatus("new", "not started", 0)
    try:
        saved = read_json(run / "config.json")
        record = read_json(run / CELL_RECORD) if (run / CELL_RECORD).exists() else {}
    except (OSError, ValueError) as err:
        return CellStatus("stale", f"unreadable config.json or {CELL_RECORD}: {err}", 0)
    wanted = config_to_dict(dataclasses.replace(cell.config, resume=""))
    diffs = _differences(saved, wanted)
    mine = cell_record(cell)
    diffs += [f"{k} (run: {record.get(k)!r}, spec: {v!r})" for k, v in mine.items() if record.get(k) != v]
    if diffs:
        more = f" and {len(diffs) - 4} more" if len(diffs) > 4 else ""
        return CellStatus(
            "stale",
            f"{run} was trained with another config than the spec's: {'; '.join(diffs[:4])}{more}. "
            "Restore the spec, or move the folder away to train the cell anew",
            0,
        )
    ckpt = latest_checkpoint(run)
    if ckpt is None:
        iteration = results_iteration(run, cell.arm.eval_episodes, cell.arm.eval_seed)
        if iteration and _budget_reached(cell, iteration) and (run / "summary.txt").exists():
            return CellStatus("finished", f"iteration {iteration} (checkpoints removed)", iteration)
        return CellStatus("unstarted", "config.json without a checkpoint", 0)
    iteration = int(ckpt.stem.split("_")[1])
    if _budget_reached(cell, iteration) and (run / "summary.txt").exists():
        if final_eval_path(cell, iteration).exists():
            return CellStatus("finished", f"iteration {iteration}", iteration)
        if (run / "eval" / f"eval_{iteration:07d}.json").exists():
            return CellStatus("trained", f"iteration {iteration}, the spec's evaluation missing", iteration)
    return CellStatus("interrupted", f"checkpoint at iteration {iteration}", iteration)


@contextlib.contextmanager
def _output_to(log: Path) -> Iterator[None]:
    """Send this process's stdout and stderr (file descriptors too: torch and numba write there) to
    ``log`` for the block; restored after (a Ray worker runs many cells)."""
    log.parent.mkdir(parents=True, exist_ok=True)
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with open(log, "a") as f:
        os.dup2(f.fileno(), 1)
        os.dup2(f.fileno(), 2)
        try:
            yield
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])


def run_cell(cell: Cell, log: Path) -> CellOutcome:
    """Bring ``cell`` to ``finished``: train, resume or evaluate as its state says. Never raises for a
    failing run (the outcome carries the error; the traceback goes to ``log``); KeyboardInterrupt (the
    runner's SIGINT / SIGTERM stop, after its checkpoint) comes back as 'interrupted'."""
    t0 = time.perf_counter()
    try:
        with _output_to(log):
            print(f"\n=== {time.strftime('%Y-%m-%d %H:%M:%S')} {cell.key} ({cell.run_dir})", flush=True)
            try:
                action, detail = _complete(cell)
            except Exception:
                traceback.print_exc()
                raise
    except KeyboardInterrupt:
        return CellOutcome(cell.key, "interrupted", time.perf_counter() - t0, "stopped by a signal")
    except Exception as err:  # one failing cell is reported; the grid goes on with the others
        line = f"{type(err).__name__}: {err}".splitlines()[0]
        return CellOutcome(cell.key, "failed", time.perf_counter() - t0, f"{line} (log: {log})")
    return CellOutcome(cell.key, action, time.perf_counter() - t0, detail)


def _complete(cell: Cell) -> tuple[str, str]:
    from curiofly.train.evaluate import evaluate_run
    from curiofly.train.runner import train

    status = cell_status(cell)
    if status.state == "finished":
        return "skipped", status.detail
    if status.state == "stale":
        raise ValueError(status.detail)
    cfg = cell.config
    action, detail = "trained", ""
    if status.state == "unstarted":  # killed before its first checkpoint: nothing worth keeping
        shutil.rmtree(cell.run_dir)
    if status.state == "interrupted":
        cfg = dataclasses.replace(cfg, resume=str(cell.run_dir))
        action, detail = "resumed", f"from iteration {status.iteration}"
    if status.state == "trained":
        action, detail = "evaluated", status.detail
    else:
        cell.run_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(cell.run_dir / CELL_RECORD, json.dumps(cell_record(cell), indent=1) + "\n")
        train(cfg, echo=False)
    if cell.arm.eval_seed is not None:
        evaluate_run(
            cell.run_dir, cell.arm.eval_episodes, seed=cell.arm.eval_seed,
            trajectories=cfg.output.eval_trajectories,
        )  # fmt: skip
    return action, detail
