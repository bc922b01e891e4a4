"""A progress bar over a whole grid: cells done, running and failed, and an ETA.

Progress is read from the run folders themselves (the last row of each running cell's metrics.jsonl:
its env steps, or its training time under a wall-clock budget), so it is the same for local workers and
for Ray tasks on other nodes that write to the shared grid folder. The bar counts cells, fractions
included, so its ETA is that of the whole grid.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from curiofly.grid.spec import Cell

__all__ = ["GridProgress", "cell_fraction"]


def _last_row(metrics: Path) -> dict | None:
    """The last complete line of a metrics.jsonl, read from its end (the file grows for hours)."""
    try:
        with metrics.open("rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - 65536))
            lines = f.read().splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        try:
            row = json.loads(line)
        except ValueError:
            continue  # a line being written
        if isinstance(row, dict):
            return row
    return None


def cell_fraction(cell: Cell) -> float:
    """How far ``cell`` has trained, in [0, 1), from its metrics.jsonl (0 if nothing is logged)."""
    row = _last_row(cell.run_dir / "metrics.jsonl")
    if row is None:
        return 0.0
    cfg = cell.config
    fraction = float(row.get("env_steps") or 0) / (cfg.num_iterations * cfg.iteration_env_steps)
    if cfg.max_wall_s > 0:
        fraction = max(fraction, float(row.get("wall_s") or 0) / cfg.max_wall_s)
    return min(fraction, 0.99)  # the last 1 %: the final evaluation


class GridProgress:
    """tqdm over the cells of one grid invocation.

    Args:
        cells: every cell of the grid.
        done: keys of the cells already finished before this invocation.
        enabled: draw the bar (stderr); False: only `close` prints the final counts.
    """

    def __init__(self, cells: list[Cell], done: set[str], enabled: bool = True) -> None:
        from tqdm import tqdm

        from curiofly.train.progress import bar_interval

        self.cells = {c.key: c for c in cells}
        self.done = set(done)
        self.failed: set[str] = set()
        self.started = time.time()
        self._interval = bar_interval(sys.stderr)  # s between redraws
        self.bar = tqdm(
            total=len(cells),
            initial=len(self.done),
            unit="cell",
            file=sys.stderr,
            mininterval=self._interval,
            disable=not enabled,
            dynamic_ncols=True,
            bar_format="{desc} {percentage:3.0f}%|{bar}| {n:.1f}/{total} cells [{elapsed}<{remaining}]"
            "{postfix}",
        )
        self.bar.set_description("grid")
        self._drawn = -math.inf  # time.monotonic() of the last redraw

    def _touched(self, cell: Cell) -> bool:
        """Whether the cell wrote to its folder during this invocation (it is running)."""
        for name in ("metrics.jsonl", "config.json"):
            try:
                if (cell.run_dir / name).stat().st_mtime >= self.started:
                    return True
            except OSError:
                continue
        return False

    def finish(self, key: str, failed: bool) -> None:
        """Count cell ``key`` as ended (done or failed)."""
        (self.failed if failed else self.done).add(key)

    def refresh(self, running: set[str] | None = None) -> None:
        """Redraw; ``running`` the keys the backend knows to run (None: the cells whose folders changed
        since this invocation started and that have not ended)."""
        ended = self.done | self.failed
        open_cells = [c for k, c in self.cells.items() if k not in ended]
        if running is None:
            running = {c.key for c in open_cells if self._touched(c)}
        partial = sum(cell_fraction(self.cells[k]) for k in running if k not in ended)
        self.bar.n = len(ended) + partial
        postfix = f"done {len(self.done)}, running {len(running)}, failed {len(self.failed)}"
        now = time.monotonic()
        due = now - self._drawn >= self._interval
        self.bar.set_postfix_str(postfix, refresh=due)  # redraw at most every mininterval
        if due:
            self._drawn = now

    def close(self) -> None:
        """Final draw."""
        self.bar.n = len(self.done | self.failed)
        self.bar.set_postfix_str(f"done {len(self.done)}, running 0, failed {len(self.failed)}")
        self.bar.close()
