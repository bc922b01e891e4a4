"""The SAC baseline (SPEC §8): Stable-Baselines3's SAC with its default parameters, in curiofly's run format.

``curiofly train --algo sac --task {l2fc,hover} ...`` trains ``stable_baselines3.SAC("MlpPolicy")`` on
the batched env through `curiofly.algos.sb3_vec_env.SB3VecEnv` and writes the same run folder as PPO
(see `curiofly.train.runner`): config.json, metrics.csv / metrics.jsonl, tb/, visitation/, checkpoints/,
eval/ and summary.txt.

- Environment: on the command line ``--task`` takes the env (task config, sim, vehicle) and the metrics
  window of PPO's preset for that task (`task_base`), so both algorithms train on the same env.
- Iterations: SAC has no rollouts, so a metrics row covers a window of ``window_steps`` environment steps,
  PPO's rollout size (16384 for L2FC, 4096 with the Hover preset), so SAC and PPO curves share x
  positions. The row has every PPO column, in PPO's order; the PPO update columns that SAC cannot
  fill (`PPO_ONLY_COLUMNS`) are NaN (empty cells); SAC's own follow: loss/actor, loss/critic,
  loss/ent_coef, sac/ent_coef (window means over the gradient steps), sac/n_updates, sac/replay_size.
  ``time/rollout_s`` is the time spent inside the env's step, ``time/update_s`` the rest (SAC's action
  selection, replay buffer and gradient steps interleave with the env steps).
- Checkpoints (``checkpoints/ckpt_<iteration>.pt``, written atomically): the SB3 model (its own zip
  format, as a uint8 tensor: networks, optimisers, entropy coefficient, step counters) and the filled part of
  the replay buffer, so ``--resume`` continues where the run stopped.
- Defaults are SB3 2.x's: buffer 1e6, learning_starts 100, batch 256, tau 0.005, gamma 0.99, train_freq 1,
  gradient_steps 1, lr 3e-4, entropy coefficient learned ("auto"), MlpPolicy [256, 256]. One env copy by
  default (as the paper's single env); with N copies SB3 does ``gradient_steps`` gradient steps per step
  of the vector env, i.e. per N transitions.

>>> cfg = SACTrainConfig(task="hover", total_steps=100_000)
>>> cfg.window_steps, cfg.num_iterations, cfg.sac.sb3_kwargs()["policy_kwargs"]
(16384, 7, {'net_arch': [256, 256]})
>>> # train_sac(cfg) writes runs/hover-sac-s0-<date>-<time>/
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
import tyro
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.logger import Logger
from torch import Tensor

from curiofly.algos.sac_config import SACConfig, SACTrainConfig, task_base
from curiofly.algos.sb3_vec_env import SB3VecEnv
from curiofly.config import TaskConfig
from curiofly.train.checkpoint import (
    atomic_write_text,
    latest_checkpoint,
    load_checkpoint,
    read_json,
    save_checkpoint,
)
from curiofly.train.cli import flag_value, resume_config
from curiofly.train.config import config_from_dict, config_to_dict
from curiofly.train.logger import MetricsLogger
from curiofly.train.progress import Progress
from curiofly.train.runner import finish_run, resolve_run_dir
from curiofly.train.trainer import BatchedEnv, build_env

__all__ = [
    "PPO_ONLY_COLUMNS",
    "SACConfig",
    "SACRunResult",
    "SACTrainConfig",
    "load_sac_for_eval",
    "load_sac_policy",
    "main",
    "parse_sac_config",
    "task_base",
    "train_sac",
]

PPO_ONLY_COLUMNS = (
    "loss/policy",
    "loss/entropy",
    "ppo/approx_kl",
    "ppo/clip_frac",
    "loss/total",
    "loss/value",
    "ppo/grad_norm",
    "ppo/explained_var",
    "ppo/std",
    "ppo/minibatches",
)
"""The PPO update's metric columns (curiofly.algos.ppo), written as NaN by SAC so both share columns."""

_SB3_KEYS = {
    "train/actor_loss": "loss/actor",
    "train/critic_loss": "loss/critic",
    "train/ent_coef_loss": "loss/ent_coef",
    "train/ent_coef": "sac/ent_coef",
}
_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
_FIXED_ON_RESUME = (
    "buffer_size",
    "train_freq",
    "n_steps",
    "ent_coef",
    "target_entropy",
    "use_sde",
    "net_arch",
)
_CHUNK_STEPS = 1024  # env steps per SB3 learn() call: how often the progress bar moves


class SACRunResult(NamedTuple):
    """What `train_sac` leaves behind."""

    run_dir: Path
    model: SAC
    eval_summary: dict[str, float] | None
    summary: str


class _WindowLogger(Logger):
    """SB3 logger without outputs that averages SAC's train/* values over a metrics window."""

    def __init__(self) -> None:
        super().__init__(folder=None, output_formats=[])
        self.sums = dict.fromkeys(_SB3_KEYS.values(), 0.0)
        self.counts = dict.fromkeys(_SB3_KEYS.values(), 0)

    def record(self, key: str, value: Any, exclude: str | tuple[str, ...] | None = None) -> None:
        name = _SB3_KEYS.get(key)
        if name is not None:
            self.sums[name] += float(value)
            self.counts[name] += 1

    def pop_means(self) -> dict[str, float]:
        out = {k: self.sums[k] / c if (c := self.counts[k]) else math.nan for k in self.sums}
        self.sums, self.counts = dict.fromkeys(self.sums, 0.0), dict.fromkeys(self.counts, 0)
        return out


# ------------------------------------------------------------------------------------- checkpoints
def _replay(model: SAC) -> ReplayBuffer:
    if model.replay_buffer is None:
        raise RuntimeError("the SAC model has no replay buffer")
    return model.replay_buffer


# Arrays travel as tensors: torch.save stores tensor data raw, while pickled numpy arrays and bytes grow
# by about a third under its pickle protocol 2.
def _buffer_state(buf: ReplayBuffer) -> dict[str, Any]:
    n = buf.buffer_size if buf.full else buf.pos
    return {"pos": buf.pos, "full": buf.full, "buffer_size": buf.buffer_size} | {
        k: torch.from_numpy(getattr(buf, k)[:n])
        for k in _BUFFER_ARRAYS  # (n, N, ...) filled rows
    }


def _restore_buffer(buf: ReplayBuffer, state: dict[str, Any]) -> None:
    if (
        state["buffer_size"] != buf.buffer_size
        or state["observations"].shape[1:] != buf.observations.shape[1:]
    ):
        raise ValueError(
            "--resume: the checkpoint's replay buffer does not fit this run (buffer_size, num_envs)"
        )
    for k in _BUFFER_ARRAYS:
        getattr(buf, k)[: len(state[k])] = state[k].numpy()
    buf.pos, buf.full = int(state["pos"]), bool(state["full"])


def _checkpoint(run_dir: Path, model: SAC, cfg: SACTrainConfig, counters: dict[str, Any]) -> Path:
    blob = io.BytesIO()
    model.save(blob)
    state = {
        "algo": "sac",
        "sb3_model": torch.frombuffer(bytearray(blob.getvalue()), dtype=torch.uint8),  # SB3's zip
        "replay_buffer": _buffer_state(_replay(model)) if cfg.checkpoint_replay_buffer else None,
        # SB3 samples replay minibatches from numpy's legacy global generator
        "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state()},  # noqa: NPY002
        "counters": dict(counters, env_steps=model.num_timesteps * cfg.task_config.action_repeat),
        "config": config_to_dict(dataclasses.replace(cfg, resume="")),
    }
    return save_checkpoint(run_dir, counters["iteration"], state, cfg.output.keep_checkpoints)


def _load_model(state: dict[str, Any], cfg: SACTrainConfig, vec: SB3VecEnv | None) -> SAC:
    if state.get("algo") != "sac":
        raise ValueError("not a SAC checkpoint: evaluate or resume it with its own --algo")
    live = {k: v for k, v in cfg.sac.sb3_kwargs().items() if k not in _FIXED_ON_RESUME + ("policy_kwargs",)}
    extra = live if vec is not None else {"buffer_size": 1}  # evaluation: no replay memory
    blob = io.BytesIO(state["sb3_model"].numpy().tobytes())
    return SAC.load(blob, env=vec, device=cfg.device, **extra)


def _check_resume(cfg: SACTrainConfig, saved: dict[str, Any]) -> None:
    old = config_from_dict(SACTrainConfig, saved)
    for name in _FIXED_ON_RESUME:
        if getattr(old.sac, name) != getattr(cfg.sac, name):
            raise ValueError(
                f"--resume: SACConfig.{name} cannot change in a run ({getattr(old.sac, name)!r})"
            )
    if old.num_envs != cfg.num_envs:
        raise ValueError(f"--resume: SACTrainConfig.num_envs cannot change in a run ({old.num_envs})")


def _save_visitation(
    run_dir: Path, vec: SB3VecEnv, first: int, last: int, steps: int, task: TaskConfig
) -> None:
    grid = vec.visitation
    if grid is None:
        return
    path = run_dir / "visitation" / f"visit_{last:07d}.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        path,
        counts=grid.cpu().numpy(),  # (200, 200) cells [ix, iy] over [-10, 10]^2 m (PPO's format)
        first_iteration=first,
        last_iteration=last,
        env_steps=steps,
        half_width=task.visitation_half_width,
        cell=task.visitation_cell,
    )
    vec.reset_visitation()


# ------------------------------------------------------------------------------------- the run
def _train_window(
    model: SAC,
    vec: SB3VecEnv,
    sb3_logger: _WindowLogger,
    boundary: int,
    chunk: int,
    progress: Progress,
    repeat: int,
) -> dict[str, float]:
    """Train until ``model.num_timesteps`` (agent steps) reaches ``boundary``; the window's metrics row
    (PPO's columns; ``repeat`` environment steps per agent step)."""
    n = vec.num_envs
    vec.start_window((boundary - model.num_timesteps) // n)
    t0, env0, steps0 = time.perf_counter(), vec.env_time_s, model.num_timesteps
    while model.num_timesteps < boundary:
        k = min(chunk, boundary - model.num_timesteps)
        # one learn() call is exactly k steps of one long learn(): SB3 keeps its counters and last obs
        model.learn(k, reset_num_timesteps=False, log_interval=None)  # type: ignore[arg-type]
        progress.update(k * repeat, {})
    wall, env_s = time.perf_counter() - t0, vec.env_time_s - env0
    steps = (model.num_timesteps - steps0) * repeat
    metrics = vec.summarize_window()
    metrics.update(dict.fromkeys(PPO_ONLY_COLUMNS, math.nan))
    metrics["time/curiosity_s"] = 0.0
    metrics["time/rollout_s"] = env_s
    metrics["time/update_s"] = wall - env_s
    metrics["perf/env_steps_per_s"] = steps / wall
    metrics["perf/rollout_steps_per_s"] = steps / env_s if env_s > 0 else math.nan
    metrics.update(sb3_logger.pop_means())
    metrics["sac/n_updates"] = float(model._n_updates)
    metrics["sac/replay_size"] = float(_replay(model).size() * n)
    return metrics


def train_sac(
    cfg: SACTrainConfig,
    *,
    env: BatchedEnv | None = None,
    eval_env: BatchedEnv | None = None,
    echo: bool = True,
) -> SACRunResult:
    """Train SB3 SAC per ``cfg`` and write the run folder; resume if ``cfg.resume`` names one.

    Args:
        cfg: the resolved configuration.
        env: the training env (default: built from ``cfg``, as PPO's).
        eval_env: the env of the final evaluation (default: fresh seeds, as ``curiofly eval``).
        echo: print the summary at the end (it is also written to summary.txt).

    Returns:
        `SACRunResult`.
    """
    run_dir = resolve_run_dir(cfg)  # type: ignore[arg-type]  # duck-typed: out, name, task, algo, seed
    if not cfg.resume and (run_dir / "config.json").exists():
        raise ValueError(
            f"{run_dir} already holds a run: continue it with --resume {run_dir}, or pick --name"
        )
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    if cfg.flush_denormal and torch.device(cfg.device).type == "cpu":
        torch.set_flush_denormal(True)
    env = env if env is not None else build_env(cfg)  # type: ignore[arg-type]
    if env.num_envs != cfg.num_envs:
        raise ValueError(f"SACTrainConfig.num_envs is {cfg.num_envs} but the env has {env.num_envs} copies")
    vec = SB3VecEnv(env)
    counters: dict[str, Any] = {"iteration": 0, "env_steps": 0, "episodes": 0, "elapsed_s": 0.0}
    resume_iteration = None
    if cfg.resume:
        ckpt = latest_checkpoint(run_dir)
        if ckpt is None:
            raise ValueError(f"--resume {run_dir}: no checkpoint under {run_dir / 'checkpoints'}")
        state = load_checkpoint(ckpt)  # on CPU: SB3 moves its own tensors
        _check_resume(cfg, state["config"])
        model = _load_model(state, cfg, vec)
        if state["replay_buffer"] is not None:
            _restore_buffer(_replay(model), state["replay_buffer"])
        torch.set_rng_state(state["rng"]["torch"])
        np.random.set_state(state["rng"]["numpy"])  # noqa: NPY002 (SB3's replay sampling)
        counters = dict(state["counters"])
        resume_iteration = int(counters["iteration"])
        vec.seed(cfg.seed + 1_000_003 * resume_iteration)  # fresh episodes, as a resumed PPO run
    else:
        model = SAC("MlpPolicy", vec, seed=cfg.seed, device=cfg.device, verbose=0, **cfg.sac.sb3_kwargs())
    sb3_logger = _WindowLogger()
    model.set_logger(sb3_logger)
    run_dir.mkdir(parents=True, exist_ok=True)
    saved = json.dumps(config_to_dict(dataclasses.replace(cfg, resume="")), indent=1)
    atomic_write_text(run_dir / "config.json", saved + "\n")
    logger = MetricsLogger(run_dir, cfg.output.tensorboard, resume_iteration)
    # SB3 counts agent steps; the budget, the window and the logs count environment steps (SPEC §1)
    repeat = cfg.task_config.action_repeat
    window = cfg.window_steps // repeat
    total = cfg.num_iterations * window
    unit = cfg.num_envs * cfg.sac.train_freq
    chunk = unit * max(1, _CHUNK_STEPS // unit)
    progress = Progress(total * repeat, model.num_timesteps * repeat, cfg.output.progress)
    vis_start = counters["iteration"] + 1
    ckpt_path = latest_checkpoint(run_dir)
    try:
        while model.num_timesteps < total:
            boundary = (model.num_timesteps // window + 1) * window
            metrics = _train_window(model, vec, sb3_logger, boundary, chunk, progress, repeat)
            counters["iteration"] += 1
            counters["env_steps"] = model.num_timesteps * repeat
            counters["episodes"] += int(metrics.get("episode/count", 0))
            counters["elapsed_s"] += metrics["time/rollout_s"] + metrics["time/update_s"]
            it = counters["iteration"]
            logger.log(it, counters["env_steps"], counters["elapsed_s"], metrics)
            progress.update(0, metrics)
            if it % cfg.output.visitation_every == 0:
                _save_visitation(run_dir, vec, vis_start, it, counters["env_steps"], cfg.task_config)
                vis_start = it + 1
            if it % cfg.output.checkpoint_every == 0:
                ckpt_path = _checkpoint(run_dir, model, cfg, counters)
    except KeyboardInterrupt:
        progress.close()
        ckpt_path = _checkpoint(run_dir, model, cfg, counters)
        logger.close()
        print(
            f"\ninterrupted at iteration {counters['iteration']} "
            f"({model.num_timesteps * repeat:,} env steps); "
            f"checkpoint {ckpt_path}\ncontinue with: curiofly train --resume {run_dir}",
            file=sys.stderr,
        )
        raise
    progress.close()
    logger.close()
    it = counters["iteration"]
    if vis_start <= it:
        _save_visitation(run_dir, vec, vis_start, it, model.num_timesteps * repeat, cfg.task_config)
    if ckpt_path is None or not ckpt_path.name.endswith(f"{it:07d}.pt"):
        ckpt_path = _checkpoint(run_dir, model, cfg, counters)
    info = {**counters, "algo": "sac", "task": cfg.task, "iterations": it, "checkpoint": ckpt_path}
    eval_summary, text = finish_run(run_dir, cfg.output, info, logger.rows, eval_env, echo)
    return SACRunResult(run_dir, model, eval_summary, text)


# ------------------------------------------------------------------------------------- evaluation
def _load_run(run: str | Path, checkpoint: str, device: str) -> tuple[SACTrainConfig, SAC, dict[str, Any]]:
    run = Path(run)
    if not (run / "config.json").exists():
        raise ValueError(f"{run} is not a run folder (no config.json); pass the folder curiofly train wrote")
    cfg = config_from_dict(SACTrainConfig, read_json(run / "config.json"))
    if device:
        cfg = dataclasses.replace(cfg, device=device)
    state = load_checkpoint(checkpoint or run)
    model = _load_model(state, cfg, None)
    model.policy.set_training_mode(False)
    return cfg, model, state


def load_sac_for_eval(
    run: str | Path, checkpoint: str = "", device: str = ""
) -> tuple[SACTrainConfig, Callable[[Tensor], Tensor], dict[str, Any]]:
    """(config, deterministic policy on raw obs tensors (N, 38) -> (N, 4), checkpoint) of a SAC run.

    The same contract as `curiofly.train.evaluate.load_policy`, so ``curiofly eval`` can use it as is.
    The action is SAC's deterministic one: tanh of the Gaussian's mean.
    """
    cfg, model, state = _load_run(run, checkpoint, device)
    actor = model.actor

    @torch.no_grad()
    def policy(obs: Tensor) -> Tensor:
        return actor(obs.to(model.device, torch.float32), deterministic=True)

    return cfg, policy, state


def load_sac_policy(
    run_dir: str | Path, checkpoint: str = "", device: str = "cpu"
) -> Callable[[np.ndarray], np.ndarray]:
    """The deterministic policy of a SAC run on numpy: obs (N, 38) (or (38,)) -> actions (N, 4) in [-1, 1].

    >>> # act = load_sac_policy("runs/hover-sac-s0-..."); act(np.zeros((2, 38), np.float32)).shape
    """
    _, model, _ = _load_run(run_dir, checkpoint, device)

    def act(obs: np.ndarray) -> np.ndarray:
        actions, _ = model.predict(np.asarray(obs, dtype=np.float32), deterministic=True)
        return actions

    return act


# ------------------------------------------------------------------------------------- command line
def parse_sac_config(argv: list[str]) -> SACTrainConfig:
    """The full `SACTrainConfig` from command-line flags (flags override a base, as for PPO).

    Base: ``--resume RUN``'s config.json, else `task_base` of ``--task`` (default 'l2fc').
    """
    resume = flag_value(argv, "--resume")
    if resume:
        data = resume_config(resume)
        if data.get("algo") != "sac":
            raise ValueError(f"--resume {resume}: a {data.get('algo')!r} run, not a SAC run")
        base = dataclasses.replace(config_from_dict(SACTrainConfig, data), resume=resume)
    else:
        base = task_base(flag_value(argv, "--task") or "l2fc", flag_value(argv, "--preset"))
    description = (
        "Train Stable-Baselines3's SAC (default hyperparameters, SPEC §8) on a curiofly task and write a run "
        "folder like PPO's (config.json, metrics.csv/jsonl, tb/, visitation/, checkpoints/, eval/)."
    )
    return tyro.cli(
        SACTrainConfig, default=base, args=argv, prog="curiofly train --algo sac", description=description
    )


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``curiofly train --algo sac`` (the train CLI hands its argv over unchanged)."""
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        train_sac(parse_sac_config(args))
    except ValueError as err:
        print(f"curiofly train: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
