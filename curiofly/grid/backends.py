"""Where the cells run: local worker processes, or Ray tasks (a local instance or a cluster).

Both take the cells to run and report each `CellOutcome` as it arrives (``on_outcome``) while calling
``tick`` about once a second (the progress bar). A cell is always `curiofly.grid.cell.run_cell`, which
reads the cell's state from its folder, so a cell that Ray retries on another node, or that a rerun
meets half done, just continues.

- ``local``: one fresh process per cell (spawned: no state leaks from one run into the next, and a
  crash or an out-of-memory kill costs that cell only), at most ``workers`` at a time.
- ``ray``: one Ray task per cell declaring ``num_cpus = threads`` and ``num_gpus = gpus``; Ray places
  them on the cluster's nodes. The grid folder must be a path every node shares.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from curiofly.grid.cell import CellOutcome, run_cell
from curiofly.grid.spec import Cell

__all__ = ["cell_log", "default_workers", "run_local", "run_ray"]

OnOutcome = Callable[[CellOutcome], None]
Tick = Callable[[set[str] | None], None]


def default_workers(threads: int = 1) -> int:
    """Cells at once on this machine: its usable cores / threads per cell (at least 1)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return max(1, cores // max(1, threads))


def cell_log(grid_dir: Path, cell: Cell) -> Path:
    """GRID_DIR/logs/<arm>-s<seed>.log: the cell's stdout and stderr (appended on every attempt)."""
    return grid_dir / "logs" / f"{cell.arm.name}-s{cell.seed}.log"


def _process_main(cell: Cell, log: Path, conn: Connection, threads: int) -> None:
    """Body of a local worker process: one cell, its outcome sent back through ``conn``."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ[var] = str(threads)
    conn.send(run_cell(cell, log))
    conn.close()


def run_local(cells: list[Cell], grid_dir: Path, workers: int, on_outcome: OnOutcome, tick: Tick) -> None:
    """Run ``cells`` in at most ``workers`` processes at a time, one process per cell.

    Ctrl-C reaches the workers too (same process group): each stops after its iteration with a
    checkpoint, as ``curiofly train`` does, and the KeyboardInterrupt is raised here once they exited.
    A SIGTERM sent to this process alone (``kill PID``) is passed on to the workers and then handled
    as Ctrl-C, so that no worker outlives the grid.
    """
    ctx = multiprocessing.get_context("spawn")
    queue = list(cells)
    running: dict[str, tuple[Any, Connection, Cell]] = {}

    def on_sigterm(signum: int, frame: object) -> None:
        for proc, _, _ in running.values():
            if proc.is_alive():
                os.kill(proc.pid, signal.SIGTERM)  # each stops after its iteration, with a checkpoint
        raise KeyboardInterrupt

    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, on_sigterm) if main_thread else None
    try:
        while queue or running:
            while queue and len(running) < workers:
                cell = queue.pop(0)
                parent, child = ctx.Pipe(duplex=False)
                proc = ctx.Process(
                    target=_process_main,
                    args=(cell, cell_log(grid_dir, cell), child, cell.arm.threads),
                    name=f"curiofly-grid {cell.key}",
                )
                proc.start()
                child.close()
                running[cell.key] = (proc, parent, cell)
            for key, (proc, conn, cell) in list(running.items()):
                outcome = conn.recv() if conn.poll() else None
                if outcome is None and proc.is_alive():
                    continue
                proc.join()
                conn.close()
                del running[key]
                if outcome is None:  # died without a word: killed (OOM?) or crashed in C
                    log = cell_log(grid_dir, cell)
                    outcome = CellOutcome(
                        key, "failed", 0.0, f"worker exited with code {proc.exitcode} (log: {log})"
                    )
                on_outcome(outcome)
            tick(set(running))
            time.sleep(0.5)
    except KeyboardInterrupt:
        for proc, _, _ in running.values():
            proc.join(timeout=120)  # let each write its checkpoint
        raise
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
        for proc, _, _ in running.values():
            if proc.is_alive():
                proc.terminate()


def _package_root() -> str:
    """The folder that holds this curiofly package (a local Ray instance's workers import it from there)."""
    import curiofly

    return str(Path(curiofly.__file__).resolve().parents[1])


def run_ray(
    cells: list[Cell],
    grid_dir: Path,
    workers: int | None,
    address: str,
    on_outcome: OnOutcome,
    tick: Tick,
) -> None:
    """Run ``cells`` as Ray tasks: on the instance already initialised in this process, on the
    cluster at ``address`` ('auto': the one ``ray start`` made on this node), or else on a local
    instance started here (and shut down after). ``workers`` bounds the tasks in flight (None: as
    many as the cluster's resources allow)."""
    import ray

    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address)
        else:
            cpus = sum(c.arm.threads for c in cells[: workers or default_workers()]) or 1
            env = {
                "env_vars": {
                    "PYTHONPATH": os.pathsep.join(
                        filter(None, [_package_root(), os.environ.get("PYTHONPATH")])
                    )
                }
            }
            ray.init(num_cpus=cpus, include_dashboard=False, runtime_env=env, log_to_driver=False)
        started = True
    task = ray.remote(_ray_cell)
    queue = list(cells)
    refs: dict[Any, Cell] = {}
    try:
        while queue or refs:
            while queue and (workers is None or len(refs) < workers):
                cell = queue.pop(0)
                options: dict[str, Any] = {"num_cpus": cell.arm.threads, "name": f"curiofly-grid {cell.key}"}
                if cell.arm.gpus:
                    options["num_gpus"] = cell.arm.gpus
                # a task lost with its node is retried: run_cell resumes from the shared folder
                ref = task.options(max_retries=2, retry_exceptions=False, **options).remote(
                    cell, str(cell_log(grid_dir, cell))
                )
                refs[ref] = cell
            ready, _ = ray.wait(list(refs), num_returns=1, timeout=1.0)
            for ref in ready:
                cell = refs.pop(ref)
                try:
                    outcome = ray.get(ref)
                except Exception as err:  # the task itself died (worker crash, node lost past retries)
                    line = f"{type(err).__name__}: {err}".splitlines()[0]
                    outcome = CellOutcome(
                        cell.key, "failed", 0.0, f"{line} (log: {cell_log(grid_dir, cell)})"
                    )
                on_outcome(outcome)
            tick(None)
    except KeyboardInterrupt:
        for ref in refs:
            ray.cancel(ref)  # KeyboardInterrupt in the task: the runner checkpoints and stops
        ray.wait(list(refs), num_returns=len(refs), timeout=120)
        raise
    finally:
        if started:
            ray.shutdown()


def _ray_cell(cell: Cell, log: str) -> CellOutcome:
    """A Ray task: one cell (torch threads follow the cell's config; Ray sets OMP_NUM_THREADS from
    num_cpus)."""
    return run_cell(cell, Path(log))
