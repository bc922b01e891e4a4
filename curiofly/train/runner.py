"""The training run: `Trainer` iterations with logging, visitation grids, checkpoints and a final evaluation.

Run folder layout::

    RUN/
      config.json                 the full resolved TrainConfig
      metrics.csv, metrics.jsonl  one row per iteration (see curiofly.train.logger)
      tb/                         TensorBoard events (x axis: env steps)
      visitation/visit_<it>.npz   XY visitation counts of the window of iterations ending at <it>
      checkpoints/ckpt_<it>.pt    every checkpoint_every iterations and at the end (newest kept)
      eval/eval_<it>.json         the final evaluation (and any `curiofly eval` later)
      eval/trajectories_<it>.npz  a few evaluation trajectories for plotting
      summary.txt                 the end-of-run screen

>>> # train(TrainConfig(task="hover", total_steps=50_000)) writes runs/hover-ppo-s0-<date>-<time>/
"""

from __future__ import annotations

import dataclasses
import json
import signal
import sys
import threading
import time
from datetime import datetime
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from curiofly.curiosity.base import CuriosityModule
from curiofly.train.checkpoint import atomic_write_text, latest_checkpoint, load_checkpoint, save_checkpoint
from curiofly.train.config import OutputConfig, TrainConfig, config_to_dict
from curiofly.train.logger import MetricsLogger
from curiofly.train.progress import Progress, format_summary
from curiofly.train.trainer import BatchedEnv, CuriosityFactory, Trainer

__all__ = ["RunResult", "finish_run", "resolve_run_dir", "train"]


class RunResult(NamedTuple):
    """What `train` leaves behind."""

    run_dir: Path
    trainer: Trainer
    eval_summary: dict[str, float] | None
    summary: str


def resolve_run_dir(cfg: TrainConfig) -> Path:
    """The run folder: ``--resume`` if given, else ``out/name`` or ``out/{task}-{algo}-s{seed}-{time}``."""
    if cfg.resume:
        return Path(cfg.resume)
    name = cfg.name or f"{cfg.task}-{cfg.algo}-s{cfg.seed}-{datetime.now():%Y%m%d-%H%M%S}"
    return Path(cfg.out) / name


def _save_visitation(
    run_dir: Path, env: Any, trainer: Trainer, first_iteration: int, cfg: TrainConfig
) -> None:
    grid = getattr(env, "visitation", None)
    if grid is None:
        return
    task = cfg.task_config
    path = run_dir / "visitation" / f"visit_{trainer.iteration:07d}.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        path,
        counts=grid.cpu().numpy(),  # (200, 200) cells [ix, iy] over [-10, 10]^2 m
        first_iteration=first_iteration,
        last_iteration=trainer.iteration,
        env_steps=trainer.env_steps,
        half_width=task.visitation_half_width,
        cell=task.visitation_cell,
    )
    env.reset_visitation()


class _StopRequest:
    """SIGINT (Ctrl-C) and SIGTERM stop the run after the current iteration, with a checkpoint; a second
    signal stops at once. (A run started in the background by a shell ignores SIGINT: use kill -TERM.)"""

    def __init__(self) -> None:
        self.requested = False
        self.previous: dict[int, Any] = {}
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(sig) is not signal.SIG_IGN:
                self.previous[sig] = signal.signal(sig, self._handle)

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print(
            f"\n{signal.Signals(signum).name}: stopping after this iteration (again: at once)",
            file=sys.stderr,
        )

    def restore(self) -> None:
        """Put the previous handlers back."""
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


def _checkpoint(run_dir: Path, trainer: Trainer, cfg: TrainConfig) -> Path:
    state = trainer.state_dict()
    state["config"] = config_to_dict(cfg)
    return save_checkpoint(run_dir, trainer.iteration, state, cfg.output.keep_checkpoints)


def train(
    cfg: TrainConfig,
    *,
    curiosity: CuriosityModule | CuriosityFactory | None = None,
    env: BatchedEnv | None = None,
    eval_env: BatchedEnv | None = None,
    echo: bool = True,
) -> RunResult:
    """Train per ``cfg`` and write the run folder; resume if ``cfg.resume`` names one.

    Args:
        cfg: the resolved configuration.
        curiosity: None for plain PPO (one value head), or a curiosity module / factory: it is called
            once per rollout (intrinsic_reward, observe, update) and its r_int trains the head V_C.
        env: the training env (default: built from ``cfg``).
        eval_env: the env of the final evaluation (default: built from ``cfg`` with fresh seeds).
        echo: print the summary at the end (it is also written to summary.txt).

    Returns:
        `RunResult`.
    """
    run_dir = resolve_run_dir(cfg)
    if not cfg.resume and (run_dir / "config.json").exists():
        raise ValueError(
            f"{run_dir} already holds a run: continue it with --resume {run_dir}, or pick --name"
        )
    trainer = Trainer(cfg, env, curiosity)
    resume_iteration = None
    if cfg.resume:
        ckpt = latest_checkpoint(run_dir)
        if ckpt is None:
            raise ValueError(f"--resume {run_dir}: no checkpoint under {run_dir / 'checkpoints'}")
        trainer.load_state_dict(load_checkpoint(ckpt, map_location=cfg.device))
        resume_iteration = trainer.iteration
    saved_cfg = dataclasses.replace(cfg, resume="")
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.json", json.dumps(config_to_dict(saved_cfg), indent=1) + "\n")
    logger = MetricsLogger(run_dir, cfg.output.tensorboard, resume_iteration)
    remaining = max(0, cfg.num_iterations - trainer.iteration) * cfg.rollout_env_steps
    first_extra = (trainer.new_steps - cfg.steps_per_env) * cfg.num_envs * cfg.task_config.action_repeat
    progress = Progress(trainer.env_steps + remaining + first_extra, trainer.env_steps, cfg.output.progress)
    window_start = trainer.iteration + 1
    ckpt_path = latest_checkpoint(run_dir)
    stop = _StopRequest()
    try:
        while trainer.iteration < cfg.num_iterations:
            if stop.requested:
                raise KeyboardInterrupt
            steps_before = trainer.env_steps
            metrics = trainer.iterate()
            logger.log(trainer.iteration, trainer.env_steps, trainer.elapsed_s, metrics)
            progress.update(trainer.env_steps - steps_before, metrics)
            if trainer.iteration % cfg.output.visitation_every == 0:
                _save_visitation(run_dir, trainer.env, trainer, window_start, cfg)
                window_start = trainer.iteration + 1
            if trainer.iteration % cfg.output.checkpoint_every == 0:
                ckpt_path = _checkpoint(run_dir, trainer, cfg)
    except KeyboardInterrupt:
        progress.close()
        ckpt_path = _checkpoint(run_dir, trainer, cfg)
        logger.close()
        print(
            f"\ninterrupted at iteration {trainer.iteration}; checkpoint {ckpt_path}\n"
            f"continue with: curiofly train --resume {run_dir}",
            file=sys.stderr,
        )
        raise
    finally:
        stop.restore()
    progress.close()
    logger.close()
    if window_start <= trainer.iteration:
        _save_visitation(run_dir, trainer.env, trainer, window_start, cfg)
    if ckpt_path is None or not ckpt_path.name.endswith(f"{trainer.iteration:07d}.pt"):
        ckpt_path = _checkpoint(run_dir, trainer, cfg)
    info = {
        "algo": cfg.algo,
        "task": cfg.task,
        "iterations": trainer.iteration,
        "env_steps": trainer.env_steps,
        "episodes": trainer.episodes,
        "elapsed_s": trainer.elapsed_s,
        "checkpoint": ckpt_path,
    }
    eval_summary, text = finish_run(run_dir, cfg.output, info, logger.rows, eval_env, echo)
    return RunResult(run_dir, trainer, eval_summary, text)


def finish_run(
    run_dir: Path,
    output: OutputConfig,
    info: dict[str, Any],
    rows: list[dict[str, Any]],
    eval_env: BatchedEnv | None = None,
    echo: bool = True,
) -> tuple[dict[str, float] | None, str]:
    """The end of every run, whatever its algorithm: evaluation, overview figure, summary.txt.

    Args:
        run_dir: the run folder, with its final checkpoint written.
        output: the run's output settings (evaluation episodes and trajectories).
        info: what `format_summary` shows of the run (algo, task, iterations, env_steps, ...).
        rows: the logged metric rows.
        eval_env: the evaluation env (default: built from the run's config with fresh seeds).
        echo: print the summary.

    Returns:
        (evaluation summary or None, the summary text).
    """
    eval_summary, eval_path = None, None
    if output.eval_episodes > 0:
        from curiofly.train.evaluate import evaluate_run

        t0 = time.perf_counter()
        result, eval_path = evaluate_run(
            run_dir, output.eval_episodes, trajectories=output.eval_trajectories, env=eval_env
        )
        eval_summary = result.summary
        eval_summary["wall_s"] = time.perf_counter() - t0
    try:
        from curiofly.viz.run_figure import plot_run_overview

        plot_run_overview(run_dir)
    except (OSError, ValueError, RuntimeError) as err:  # a figure must not cost the finished run
        print(f"curiofly train: warning: overview figure not written: {err}", file=sys.stderr)
    text = format_summary(run_dir, info, rows, eval_summary, eval_path)
    atomic_write_text(run_dir / "summary.txt", text + "\n")
    if echo:
        print(text)
    return eval_summary, text
