"""The training progress bar and the one-screen summary printed at the end of a run."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

from tqdm import tqdm

from curiofly.train.evaluate import format_eval

__all__ = ["Progress", "bar_interval", "format_summary", "window_means"]

LOG_INTERVAL_S = 30.0
"""Seconds between two redraws of a bar whose stream is not a terminal (a log file, a pipe): each redraw
writes a whole line there, where a terminal overwrites one."""


def bar_interval(stream: Any = None) -> float:
    """tqdm's ``mininterval`` for a bar on ``stream`` (default stderr): tqdm's 0.1 s on a terminal,
    `LOG_INTERVAL_S` elsewhere."""
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    return 0.1 if callable(isatty) and isatty() else LOG_INTERVAL_S


def _fmt(value: float, spec: str, scale: float = 1.0, suffix: str = "") -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value * scale:{spec}}{suffix}"


class Progress:
    """tqdm bar over environment steps: steps, steps/s and ETA (tqdm's), return, success, crashes.

    Args:
        total: environment steps of the whole run.
        initial: steps already done (resume).
        enabled: False disables the bar (no output at all).
    """

    def __init__(self, total: int, initial: int = 0, enabled: bool = True) -> None:
        self.bar = tqdm(
            total=total,
            initial=initial,
            unit="step",
            unit_scale=True,
            dynamic_ncols=True,
            smoothing=0.3,
            file=sys.stderr,
            mininterval=bar_interval(sys.stderr),
            disable=not enabled,
            desc="train",
        )
        self.last: dict[str, float] = {}

    def update(self, steps: int, metrics: dict[str, float]) -> None:
        """Advance by ``steps`` and show the latest episode means (kept when no episode ended)."""
        for key in ("episode/return", "episode/success", "episode/failed_fly"):
            v = metrics.get(key, float("nan"))
            if math.isfinite(v):
                self.last[key] = v
        self.bar.set_postfix_str(
            f"ret {_fmt(self.last.get('episode/return', math.nan), '.1f')} "
            f"succ {_fmt(self.last.get('episode/success', math.nan), '.0f', 100, '%')} "
            f"crash {_fmt(self.last.get('episode/failed_fly', math.nan), '.0f', 100, '%')}",
            refresh=False,
        )
        self.bar.update(steps)

    def advance(self, steps: int) -> None:
        """Advance by ``steps`` environment steps (called while an iteration runs)."""
        self.bar.update(steps)

    def close(self) -> None:
        """Close the bar."""
        self.bar.close()


def window_means(
    rows: list[dict[str, Any]], keys: tuple[str, ...], fraction: float = 0.1, last: bool = True
) -> dict[str, float]:
    """Mean of each key over the last (or first) ``fraction`` of the rows (at least one), ignoring
    missing values."""
    size = max(1, int(len(rows) * fraction))
    tail = (rows[-size:] if last else rows[:size]) if rows else []
    out = {}
    for key in keys:
        vals = [r[key] for r in tail if r.get(key) is not None and math.isfinite(r[key])]
        out[key] = sum(vals) / len(vals) if vals else float("nan")
    return out


def format_summary(
    run_dir: Path,
    info: dict[str, Any],
    rows: list[dict[str, Any]],
    eval_summary: dict[str, float] | None,
    eval_path: Path | None,
) -> str:
    """The end-of-run screen: budget, speed, last-window training means, evaluation, output paths.

    Args:
        run_dir: the run folder.
        info: algo, task, iterations, env_steps, episodes, elapsed_s, checkpoint.
        rows: the logged metric rows.
        eval_summary: the final evaluation's summary, if one ran.
        eval_path: where it was written.
    """
    keys = (
        "episode/return",
        "episode/success",
        "episode/failed_fly",
        "episode/obstacle_hit",
        "episode/length",
    )
    sps = info["env_steps"] / info["elapsed_s"] if info["elapsed_s"] > 0 else float("nan")
    line = "-" * 78
    out = [
        line,
        f"curiofly train: {info['algo']} on {info['task']} - {info['iterations']} iterations, "
        f"{info['env_steps']:,} env steps, {info['episodes']:,} episodes",
        f"wall time {info['elapsed_s'] / 60:.1f} min in training, {sps:,.0f} env-steps/s",
    ]
    curious = any(r.get("reward/int") is not None for r in rows)
    for name, last in (("first", False), ("last", True)):  # first vs last: did it learn?
        w = window_means(rows, (*keys, "reward/int"), last=last)
        out.append(
            f"{name} 10% of training: return {_fmt(w['episode/return'], '.1f')}  "
            f"success {_fmt(w['episode/success'], '.1f', 100, '%')}  "
            f"failed fly {_fmt(w['episode/failed_fly'], '.1f', 100, '%')}  "
            f"obstacle hit {_fmt(w['episode/obstacle_hit'], '.1f', 100, '%')}  "
            f"length {_fmt(w['episode/length'], '.0f')}"
            + (f"  r_int/step {_fmt(w['reward/int'], '.4f')}" if curious else "")
        )
    if eval_summary is not None:
        out.append("evaluation (deterministic policy, fresh episodes):")
        out.extend("  " + s for s in format_eval(eval_summary).splitlines())
    out += [
        "outputs:",
        f"  run folder   {run_dir}",
        f"  config       {run_dir / 'config.json'}",
        f"  metrics      {run_dir / 'metrics.csv'}  (and metrics.jsonl; TensorBoard: tensorboard --logdir "
        f"{run_dir / 'tb'})",
        f"  visitation   {run_dir / 'visitation'}",
        f"  checkpoint   {info['checkpoint']}",
    ]
    if (run_dir / "figures" / "overview.png").exists():
        out.append(f"  figure       {run_dir / 'figures' / 'overview.png'}  (curves + visitation)")
    if (run_dir / "figures" / "flights.png").exists():
        out.append(f"  flights      {run_dir / 'figures' / 'flights.png'}  (top view + 3-D, figure 5)")
    if eval_path is not None:
        out.append(f"  evaluation   {eval_path}")
    out += [f"  evaluate again: curiofly eval {run_dir}", line]
    return "\n".join(out)
