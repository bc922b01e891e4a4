"""Per-iteration metrics of a run: ``metrics.jsonl``, ``metrics.csv`` and TensorBoard events (``tb/``).

Only the runner logs. Each row holds ``iteration``, ``env_steps``, ``wall_s`` and the iteration's
``dict[str, float]``; NaN (e.g. no episode ended this iteration) is written as an empty CSV cell and a
JSON null. When a later row brings a new key, the CSV is rewritten with the wider header.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

from curiofly.train.checkpoint import atomic_write_text

__all__ = ["MetricsLogger", "read_metrics"]

_INDEX = ("iteration", "env_steps", "wall_s")


def _clean(value: float) -> float | None:
    return None if isinstance(value, float) and not math.isfinite(value) else value


def read_metrics(run_dir: str | Path) -> list[dict[str, Any]]:
    """The rows of a run's ``metrics.jsonl`` (null for missing values). A last line cut short (the run
    was killed while writing it) is dropped: a resumed run logs that iteration again."""
    path = Path(run_dir) / "metrics.jsonl"
    if not path.exists():
        return []
    lines = [line for line in path.read_text().splitlines() if line.strip()]
    rows = []
    for i, line in enumerate(lines):
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            if i < len(lines) - 1:
                raise ValueError(f"{path}: line {i + 1} is not a JSON row") from None
    return rows


class MetricsLogger:
    """Writes the metrics of each iteration to the run folder.

    Args:
        run_dir: the run folder.
        tensorboard: also write TensorBoard scalars (x axis: environment steps).
        resume_iteration: when resuming from a checkpoint at this iteration, rows after it (logged before
            a crash, but not checkpointed) are dropped so that the files stay consistent.
    """

    def __init__(
        self, run_dir: str | Path, tensorboard: bool = True, resume_iteration: int | None = None
    ) -> None:
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.jsonl_path = self.run_dir / "metrics.jsonl"
        self.csv_path = self.run_dir / "metrics.csv"
        self.rows: list[dict[str, Any]] = []
        if resume_iteration is not None:
            self.rows = [r for r in read_metrics(self.run_dir) if r["iteration"] <= resume_iteration]
        else:
            self.jsonl_path.unlink(missing_ok=True)
        self.columns: list[str] = list(_INDEX)
        for row in self.rows:
            self._extend_columns(row)
        self._rewrite()
        self.writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            purge = None if resume_iteration is None or not self.rows else self.rows[-1]["env_steps"] + 1
            self.writer = SummaryWriter(str(self.run_dir / "tb"), purge_step=purge)

    def _extend_columns(self, row: dict[str, Any]) -> bool:
        new = [k for k in row if k not in self.columns]
        self.columns.extend(new)
        return bool(new)

    def _rewrite(self) -> None:
        """Both files from the rows, each replaced atomically (a kill mid-way loses no logged row)."""
        atomic_write_text(self.jsonl_path, "".join(json.dumps(row) + "\n" for row in self.rows))
        text = io.StringIO(newline="")
        w = csv.DictWriter(text, fieldnames=self.columns, restval="")
        w.writeheader()
        w.writerows({k: ("" if v is None else v) for k, v in row.items()} for row in self.rows)
        atomic_write_text(self.csv_path, text.getvalue())

    def log(self, iteration: int, env_steps: int, wall_s: float, metrics: dict[str, float]) -> None:
        """Append one iteration's row to every output."""
        row: dict[str, Any] = {"iteration": iteration, "env_steps": env_steps, "wall_s": round(wall_s, 3)}
        row.update({k: _clean(float(v)) for k, v in metrics.items()})
        self.rows.append(row)
        if self._extend_columns(row):
            self._rewrite()
        else:
            with open(self.jsonl_path, "a") as f:
                f.write(json.dumps(row) + "\n")
            with open(self.csv_path, "a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=self.columns, restval="")
                w.writerow({k: ("" if v is None else v) for k, v in row.items()})
        if self.writer is not None:
            for key, value in metrics.items():
                if math.isfinite(value):
                    self.writer.add_scalar(key, value, global_step=env_steps)

    def close(self) -> None:
        """Flush and close the TensorBoard writer."""
        if self.writer is not None:
            self.writer.close()
            self.writer = None
