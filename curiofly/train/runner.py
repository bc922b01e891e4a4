"""The run loop of every algorithm: an `Agent`'s iterations with logging, visitation grids, checkpoints,
a clean stop on SIGINT / SIGTERM and a final evaluation.

Run folder layout (the same for PPO and SAC)::

    RUN/
      config.json                 the full resolved TrainConfig (schema version 2)
      metrics.csv, metrics.jsonl  one row per iteration (see curiofly.train.logger)
      tb/                         TensorBoard events (x axis: env steps)
      visitation/visit_<it>.npz   XY visitation counts of the window of iterations ending at <it>
      checkpoints/ckpt_<it>.pt    every checkpoint_every iterations and at the end (the keep_checkpoints
                                  newest kept, >= 2: --resume falls back to the previous if the newest is
                                  unreadable); with the env's state, so a resumed run continues exactly
      eval/eval_<it>.json         the final evaluation (and any `curiofly eval` later)
      eval/trajectories_<it>.npz  a few evaluation trajectories for plotting
      summary.txt                 the end-of-run screen

>>> # train(TrainConfig(task=HoverConfig(), total_steps=50_000)) writes runs/hover-ppo-s0-<date>-<time>/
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

from curiofly.algos.agent import Agent, NonFiniteError
from curiofly.algos.sac_config import SACAlgo
from curiofly.curiosity.base import CuriosityModule
from curiofly.envs.contract import BatchedEnv
from curiofly.runtime import check_device, configure_process
from curiofly.train.checkpoint import (
    atomic_write_bytes,
    atomic_write_text,
    checkpoint_paths,
    latest_checkpoint,
    load_resumable,
    read_json,
    save_checkpoint,
)
from curiofly.train.config import OutputConfig, TrainConfig, config_from_dict, config_to_dict

# At import, not at the run's end: a run started from a checkout that is edited while it trains must
# evaluate with the code it trained with.
from curiofly.train.evaluate import evaluate_run
from curiofly.train.logger import MetricsLogger
from curiofly.train.progress import Progress, format_summary
from curiofly.train.trainer import CuriosityFactory, Trainer, build_env

__all__ = ["RunResult", "build_agent", "finish_run", "resolve_run_dir", "train"]


class RunResult(NamedTuple):
    """What `train` leaves behind."""

    run_dir: Path
    agent: Agent
    eval_summary: dict[str, float] | None
    summary: str


def resolve_run_dir(cfg: TrainConfig) -> Path:
    """The run folder: ``--resume`` if given, else ``out/name`` or ``out/{task}-{algo}-s{seed}-{time}``."""
    if cfg.resume:
        return Path(cfg.resume)
    name = cfg.name or f"{cfg.task_name}-{cfg.algo_name}-s{cfg.seed}-{datetime.now():%Y%m%d-%H%M%S}"
    return Path(cfg.out) / name


def build_agent(
    cfg: TrainConfig, env: BatchedEnv, curiosity: CuriosityModule | CuriosityFactory | None = None
) -> Agent:
    """The run's algorithm on ``env``: PPO's `Trainer` or the SB3 `SACAgent`.

    ``curiosity`` (PPO only) replaces the module the config names (tests give stubs).
    """
    if isinstance(cfg.algo, SACAlgo):
        if curiosity is not None:
            raise ValueError("SAC takes no curiosity module")
        from curiofly.algos.sac import SACAgent

        return SACAgent(cfg.algo, env, cfg.seed, cfg.device, cfg.task.action_repeat, cfg.max_wall_s)
    return Trainer(cfg, env, curiosity)


def _save_visitation(run_dir: Path, agent: Agent, first_iteration: int, cfg: TrainConfig) -> None:
    env = agent.env
    grid = getattr(env, "visitation", None)
    if grid is None:
        return
    path = run_dir / "visitation" / f"visit_{agent.iteration:07d}.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, lambda f: np.savez_compressed(
        f,
        counts=grid.cpu().numpy(),  # (200, 200) cells [ix, iy] over [-10, 10]^2 m
        first_iteration=first_iteration,
        last_iteration=agent.iteration,
        env_steps=agent.env_steps,
        half_width=cfg.task.visitation_half_width,
        cell=cfg.task.visitation_cell,
    ))  # fmt: skip
    env.reset_visitation()  # type: ignore[attr-defined]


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


def _checkpoint(run_dir: Path, agent: Agent, cfg: TrainConfig, window_start: int) -> Path:
    state = agent.state_dict()
    state["config"] = config_to_dict(dataclasses.replace(cfg, resume=""))
    state["run"] = {"visitation_window_start": window_start}  # the open visitation window's first iteration
    return save_checkpoint(run_dir, agent.iteration, state, cfg.output.keep_checkpoints)


def _resume(run_dir: Path, agent: Agent, cfg: TrainConfig) -> int | None:
    """Load the newest readable checkpoint into ``agent`` (saying which ones were skipped); the first
    iteration of the visitation window open at that checkpoint (None for checkpoints without it). A run
    killed before its first checkpoint starts over (same seed: the same run)."""
    if not checkpoint_paths(run_dir):
        print(f"curiofly train: {run_dir} has no checkpoint yet: starting the run over", file=sys.stderr)
        return None
    state, path, skipped = load_resumable(run_dir, map_location=cfg.device)
    for err in skipped:
        print(f"curiofly train: warning: {err}", file=sys.stderr)
    if skipped:
        print(f"curiofly train: resuming from the previous good checkpoint {path}", file=sys.stderr)
    agent.load_state_dict(state)
    if state.get("env") is None:  # the env restarts, its visitation grid with it
        return None
    return state.get("run", {}).get("visitation_window_start")


def train(
    cfg: TrainConfig,
    *,
    curiosity: CuriosityModule | CuriosityFactory | None = None,
    env: BatchedEnv | None = None,
    eval_env: BatchedEnv | None = None,
    echo: bool = True,
) -> RunResult:
    """Train per ``cfg`` (any algorithm) and write the run folder; resume if ``cfg.resume`` names one.

    Args:
        cfg: the resolved configuration.
        curiosity: PPO only: a curiosity module / factory instead of the one ``cfg.algo.curiosity``
            names (called once per rollout: intrinsic_reward, observe, update; its r_int trains V_C).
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
    check_device(cfg.device)
    configure_process(cfg.threads, cfg.flush_denormal, cfg.device, heap=cfg.keep_heap)
    env = env if env is not None else build_env(cfg)
    if env.num_envs != cfg.num_envs:
        raise ValueError(f"TrainConfig.num_envs is {cfg.num_envs} but the env has {env.num_envs} copies")
    agent = build_agent(cfg, env, curiosity)
    resume_iteration, window_start = None, None
    if cfg.resume:
        try:
            window_start = _resume(run_dir, agent, cfg)
        except ValueError as err:
            raise ValueError(f"--resume {run_dir}: {err}") from None
        resume_iteration = agent.iteration
    saved_cfg = dataclasses.replace(cfg, resume="")
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.json", json.dumps(config_to_dict(saved_cfg), indent=1) + "\n")
    logger = MetricsLogger(run_dir, cfg.output.tensorboard, resume_iteration)
    progress = Progress(agent.env_steps_after(cfg.num_iterations), agent.env_steps, cfg.output.progress)
    window_start = window_start or agent.iteration + 1
    ckpt_path = latest_checkpoint(run_dir)
    stop = _StopRequest()
    try:
        while agent.iteration < cfg.num_iterations and not _out_of_time(agent, cfg):
            if stop.requested:
                raise KeyboardInterrupt
            metrics = agent.iterate(progress.advance)
            logger.log(agent.iteration, agent.env_steps, agent.elapsed_s, metrics)
            progress.update(0, metrics)
            if agent.iteration % cfg.output.visitation_every == 0:
                _save_visitation(run_dir, agent, window_start, cfg)
                window_start = agent.iteration + 1
            if agent.iteration % cfg.output.checkpoint_every == 0:
                ckpt_path = _checkpoint(run_dir, agent, cfg, window_start)
    except NonFiniteError as err:  # the agent's state is bad: no checkpoint of it, the last good one stays
        progress.close()
        logger.close()
        raise err.saved_last(ckpt_path) from None
    except KeyboardInterrupt:
        progress.close()
        ckpt_path = _checkpoint(run_dir, agent, cfg, window_start)
        logger.close()
        print(
            f"\ninterrupted at iteration {agent.iteration} ({agent.env_steps:,} env steps); checkpoint "
            f"{ckpt_path}\ncontinue with: curiofly train --resume {run_dir}",
            file=sys.stderr,
        )
        raise
    finally:
        stop.restore()
    progress.close()
    logger.close()
    if window_start <= agent.iteration:
        _save_visitation(run_dir, agent, window_start, cfg)
        window_start = agent.iteration + 1
    if ckpt_path is None or not ckpt_path.name.endswith(f"{agent.iteration:07d}.pt"):
        ckpt_path = _checkpoint(run_dir, agent, cfg, window_start)
    info = {
        "algo": cfg.algo_name,
        "task": cfg.task_name,
        "iterations": agent.iteration,
        "env_steps": agent.env_steps,
        "episodes": agent.episodes,
        "elapsed_s": agent.elapsed_s,
        "checkpoint": ckpt_path,
    }
    eval_summary, text = finish_run(run_dir, cfg.output, info, logger.rows, eval_env, echo)
    return RunResult(run_dir, agent, eval_summary, text)


def _out_of_time(agent: Agent, cfg: TrainConfig) -> bool:
    """Whether the run's wall-clock budget (``max_wall_s``, 0: none) is spent."""
    return cfg.max_wall_s > 0 and agent.elapsed_s >= cfg.max_wall_s


def _draw_eval_flights(run_dir: Path, trajectories: dict) -> None:
    """figures/flights.png (and .pdf): the final evaluation's first flights, the paper's figure 5."""
    try:
        from curiofly.viz.flights import FlightScene, draw_flights

        cfg = config_from_dict(TrainConfig, read_json(run_dir / "config.json"))
        label = f"{run_dir.name}: {cfg.algo_name} on {cfg.task_name}; final evaluation's first flights"
        draw_flights(trajectories, run_dir / "figures" / "flights.png", FlightScene.from_config(cfg, label))
    except (OSError, ValueError, RuntimeError) as err:  # a figure must not cost the finished run
        print(f"curiofly train: warning: flights figure not written: {err}", file=sys.stderr)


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
    try:
        from curiofly.viz.run_figure import plot_run_overview

        plot_run_overview(run_dir)
    except (OSError, ValueError, RuntimeError) as err:  # a figure must not cost the finished run
        print(f"curiofly train: warning: overview figure not written: {err}", file=sys.stderr)
    if output.eval_episodes > 0:
        t0 = time.perf_counter()
        result, eval_path = evaluate_run(
            run_dir, output.eval_episodes, trajectories=output.eval_trajectories, env=eval_env
        )
        eval_summary = result.summary
        eval_summary["wall_s"] = time.perf_counter() - t0
        if result.trajectories:
            _draw_eval_flights(run_dir, result.trajectories)
    text = format_summary(run_dir, info, rows, eval_summary, eval_path)
    atomic_write_text(run_dir / "summary.txt", text + "\n")
    if echo:
        print(text)
    return eval_summary, text
