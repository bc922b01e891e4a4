"""The SAC baseline (SPEC §8): Stable-Baselines3's SAC with its default parameters, as an `Agent`.

``curiofly train --algo sac --task {l2fc,hover} ...`` trains ``stable_baselines3.SAC("MlpPolicy")`` on
the batched env through `curiofly.algos.sb3_vec_env.SB3VecEnv`; `SACAgent` implements the run loop's
`curiofly.algos.agent.Agent` contract, so the run folder is written by the same code as PPO's
(`curiofly.train.runner`): config.json, metrics.csv / metrics.jsonl, tb/, visitation/, checkpoints/,
eval/ and summary.txt.

- Iterations: SAC has no rollouts, so an iteration (a metrics row) covers a window of ``window_steps``
  environment steps, PPO's rollout size (16384 for L2FC, 4096 with the Hover preset), so SAC and PPO
  curves share x positions. The row has every PPO column, in PPO's order; the PPO update columns that
  SAC cannot fill (`PPO_ONLY_COLUMNS`) are NaN (empty cells); SAC's own follow: loss/actor,
  loss/critic, loss/ent_coef, sac/ent_coef (window means over the gradient steps), sac/n_updates,
  sac/replay_size. ``time/rollout_s`` is the time spent inside the env's step, ``time/update_s`` the
  rest (SAC's action selection, replay buffer and gradient steps interleave with the env steps).
- Checkpoints: the SB3 model (its own zip format, as a uint8 tensor: networks, optimisers, entropy
  coefficient, step counters) and the filled part of the replay buffer, so ``--resume`` continues where
  the run stopped.
- Defaults are SB3 2.x's: buffer 1e6, learning_starts 100, batch 256, tau 0.005, gamma 0.99, train_freq 1,
  gradient_steps 1, lr 3e-4, entropy coefficient learned ("auto"), MlpPolicy [256, 256]. One env copy by
  default (as the paper's single env); with N copies SB3 does ``gradient_steps`` gradient steps per step
  of the vector env, i.e. per N transitions.

>>> from curiofly.envs import make_env
>>> agent = SACAgent(SACAlgo(window_steps=64), make_env("hover", 1, compile=False), seed=0)
>>> agent.env_steps_after(3), agent.sac_kwargs["policy_kwargs"]
(192, {'net_arch': [256, 256]})
"""

from __future__ import annotations

import io
import math
import time
from typing import Any

import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.logger import Logger
from torch import Tensor

from curiofly.algos.agent import NonFiniteError, StepsHook
from curiofly.algos.sac_config import SACAlgo, SACConfig
from curiofly.algos.sb3_vec_env import SB3VecEnv
from curiofly.envs.contract import BatchedEnv, env_state, load_env_state
from curiofly.runtime import episode_seed

__all__ = ["PPO_ONLY_COLUMNS", "SACAgent", "SACAlgo", "SACConfig", "load_sac_model"]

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
    "ppo/lr",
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
_CHUNK_STEPS = 1024  # agent steps per SB3 learn() call: how often the progress bar moves


class _WindowLogger(Logger):
    """SB3 logger without outputs that averages SAC's train/* values over a metrics window."""

    def __init__(self) -> None:
        super().__init__(folder=None, output_formats=[])
        self.sums = dict.fromkeys(_SB3_KEYS.values(), 0.0)
        self.counts = dict.fromkeys(_SB3_KEYS.values(), 0)
        self.non_finite: tuple[str, float] | None = None  # the first NaN / inf SB3 reported, if any

    def record(self, key: str, value: Any, exclude: str | tuple[str, ...] | None = None) -> None:
        name = _SB3_KEYS.get(key)
        if name is not None:
            number = float(value)
            if not math.isfinite(number) and self.non_finite is None:
                self.non_finite = (name, number)
            self.sums[name] += number
            self.counts[name] += 1

    def pop_means(self) -> dict[str, float]:
        out = {k: self.sums[k] / c if (c := self.counts[k]) else math.nan for k in self.sums}
        self.sums, self.counts = dict.fromkeys(self.sums, 0.0), dict.fromkeys(self.counts, 0)
        return out


class SACAgent:
    """SB3's SAC on a batched env, one metrics window per `iterate` (the run loop's `Agent`).

    The SB3 model is built at the first iteration (or by `load_state_dict` from a checkpoint), so a
    resumed run never allocates a second replay buffer.

    Args:
        config: SAC's part of the run config.
        env: the training env (N copies).
        seed: seed of SB3 (networks, action noise, replay sampling) and of the env.
        device: torch device of SB3's networks.
        action_repeat: environment steps per agent step (SB3 counts agent steps; the budget, the window
            and the logs count environment steps, SPEC §1).
        max_wall_s: the run's wall-clock budget (``TrainConfig.max_wall_s``; 0: none). A window of SB3's
            SAC takes minutes (16,384 env steps at tens of steps per second), so the window ends early,
            after the SB3 chunk that spends the budget, rather than overshooting it by up to a window.
    """

    def __init__(
        self,
        config: SACAlgo,
        env: BatchedEnv,
        seed: int,
        device: str = "cpu",
        action_repeat: int = 1,
        max_wall_s: float = 0.0,
    ) -> None:
        unit = env.num_envs * config.sac.train_freq * action_repeat
        if config.window_steps % unit:
            raise ValueError(
                f"window_steps ({config.window_steps}) must be a multiple of num_envs * sac.train_freq * "
                f"action_repeat ({unit})"
            )
        self.config, self.env, self.seed, self.device = config, env, seed, device
        self.vec = SB3VecEnv(env)
        self.sac_kwargs = config.sac.sb3_kwargs()
        self.repeat = action_repeat
        self.max_wall_s = max_wall_s
        self.window = config.window_steps // action_repeat  # agent steps per metrics window
        train_unit = env.num_envs * config.sac.train_freq
        self.chunk = train_unit * max(1, _CHUNK_STEPS // train_unit)
        self.sb3_logger = _WindowLogger()
        self.model: SAC | None = None
        self.iteration = 0
        self.episodes = 0
        self.elapsed_s = 0.0

    @property
    def env_steps(self) -> int:
        """Environment steps taken in training (SB3's agent steps x the action repeat)."""
        return 0 if self.model is None else self.model.num_timesteps * self.repeat

    def _model(self) -> SAC:
        if self.model is None:
            self.model = SAC(
                "MlpPolicy", self.vec, seed=self.seed, device=self.device, verbose=0, **self.sac_kwargs
            )
            self.model.set_logger(self.sb3_logger)
        return self.model

    def iterate(self, on_steps: StepsHook | None = None) -> dict[str, float]:
        """Train to the end of the current metrics window; its metrics row (PPO's columns first)."""
        model = self._model()
        boundary = (model.num_timesteps // self.window + 1) * self.window
        time_left_s = self.max_wall_s - self.elapsed_s if self.max_wall_s > 0 else math.inf
        metrics = _train_window(
            model, self.vec, self.sb3_logger, boundary, self.chunk, on_steps, self.repeat, time_left_s
        )
        _check_finite(model, self.sb3_logger, self.iteration + 1)
        self.iteration += 1
        self.episodes += int(metrics.get("episode/count", 0))
        self.elapsed_s += metrics["time/rollout_s"] + metrics["time/update_s"]
        return metrics

    def env_steps_after(self, iterations: int) -> int:
        """`env_steps` once `iteration` reaches ``iterations``: whole windows."""
        return iterations * self.window * self.repeat

    @torch.no_grad()
    def act(self, obs: Tensor, deterministic: bool = True) -> Tensor:
        """Actions (N, A) in [-1, 1] for raw observations (N, O): tanh of the Gaussian's mean, or a sample."""
        model = self._model()
        return model.actor(obs.to(model.device, torch.float32), deterministic=deterministic)

    # ------------------------------------------------------------------------------------ checkpoint
    def state_dict(self) -> dict[str, Any]:
        """The SB3 model, the replay buffer (unless the config says not to), RNG states and counters."""
        model = self._model()
        blob = io.BytesIO()
        model.save(blob)
        return {
            "algo": "sac",
            "sb3_model": torch.frombuffer(bytearray(blob.getvalue()), dtype=torch.uint8),  # SB3's zip
            "replay_buffer": _buffer_state(_replay(model)) if self.config.checkpoint_replay_buffer else None,
            # SB3 samples replay minibatches from numpy's legacy global generator, the warm-up's random
            # actions from the action space's own generator (which SB3's load reseeds)
            "rng": {
                "torch": torch.get_rng_state(),
                "numpy": np.random.get_state(),  # noqa: NPY002
                "action_space": model.action_space.np_random.bit_generator.state,
            },
            "env": env_state(self.env),
            "counters": {
                "iteration": self.iteration,
                "env_steps": self.env_steps,
                "episodes": self.episodes,
                "elapsed_s": self.elapsed_s,
            },
            "fixed": {
                "num_envs": self.env.num_envs,
                **{k: getattr(self.config.sac, k) for k in _FIXED_ON_RESUME},
            },
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from a `state_dict`: the model, its replay buffer, the RNG states, the counters and,
        with the env's state in it, the env's episodes in flight and SB3's last observation (an exact
        continuation); without, the env restarts from fresh episodes (seeded from the iteration, as a
        resumed PPO run)."""
        fixed = {"num_envs": self.env.num_envs, **{k: getattr(self.config.sac, k) for k in _FIXED_ON_RESUME}}
        for name, value in state.get("fixed", {}).items():
            if fixed.get(name) != value:
                raise ValueError(f"--resume: {name} cannot change in a run ({value!r})")
        live = {k: v for k, v in self.sac_kwargs.items() if k not in (*_FIXED_ON_RESUME, "policy_kwargs")}
        exact = load_env_state(self.env, state.get("env"))
        self.model = load_sac_model(state, self.device, self.vec, live, keep_last_obs=exact)
        self.model.set_logger(self.sb3_logger)
        if state["replay_buffer"] is not None:
            _restore_buffer(_replay(self.model), state["replay_buffer"])
        rng = state["rng"]
        torch.set_rng_state(rng["torch"].cpu())
        np.random.set_state(rng["numpy"])  # noqa: NPY002 (SB3's replay sampling)
        if "action_space" in rng:
            self.model.action_space.np_random.bit_generator.state = rng["action_space"]
        c = state["counters"]
        self.iteration, self.episodes, self.elapsed_s = (
            int(c["iteration"]),
            int(c["episodes"]),
            float(c["elapsed_s"]),
        )
        if not exact:
            self.vec.seed(episode_seed(self.seed, self.iteration))


def load_sac_model(
    state: dict[str, Any],
    device: str = "cpu",
    vec: SB3VecEnv | None = None,
    overrides: dict[str, Any] | None = None,
    keep_last_obs: bool = False,
) -> SAC:
    """The SB3 model of a SAC checkpoint; without ``vec`` for acting only (no replay memory).
    ``keep_last_obs``: continue from the saved last observation (the env's state was restored too)
    instead of resetting the env at the next ``learn``.

    Raises:
        ValueError: for a checkpoint of another algorithm.
    """
    if state.get("algo") != "sac":
        raise ValueError("not a SAC checkpoint: evaluate or resume it with its own --algo")
    extra = (overrides or {}) if vec is not None else {"buffer_size": 1}
    blob = io.BytesIO(state["sb3_model"].cpu().numpy().tobytes())
    return SAC.load(blob, env=vec, device=device, force_reset=not keep_last_obs, **extra)


def _check_finite(model: SAC, sb3_logger: _WindowLogger, iteration: int) -> None:
    """NonFiniteError if a loss of the window or a parameter after it is NaN or inf (one sync)."""
    if sb3_logger.non_finite is not None:
        name, value = sb3_logger.non_finite
        raise NonFiniteError(f"SAC {name.replace('loss/', '')} loss", value, iteration)
    named: list[tuple[str, Tensor]] = list(model.policy.named_parameters())
    if model.log_ent_coef is not None:
        named.append(("log_ent_coef", model.log_ent_coef))
    norms = torch.stack(torch._foreach_norm([p.detach() for _, p in named])).tolist()
    for (name, _), value in zip(named, norms, strict=True):
        if not math.isfinite(value):
            raise NonFiniteError(f"SAC parameter {name} (norm)", value, iteration)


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
        getattr(buf, k)[: len(state[k])] = state[k].cpu().numpy()
    buf.pos, buf.full = int(state["pos"]), bool(state["full"])


# ------------------------------------------------------------------------------------- one window
def _train_window(
    model: SAC,
    vec: SB3VecEnv,
    sb3_logger: _WindowLogger,
    boundary: int,
    chunk: int,
    on_steps: StepsHook | None,
    repeat: int,
    time_left_s: float = math.inf,
) -> dict[str, float]:
    """Train until ``model.num_timesteps`` (agent steps) reaches ``boundary``, or until the chunk that
    spends ``time_left_s`` (the window's row then covers the steps taken); the window's metrics row
    (PPO's columns; ``repeat`` environment steps per agent step)."""
    n = vec.num_envs
    vec.start_window((boundary - model.num_timesteps) // n)
    t0, env0, steps0 = time.perf_counter(), vec.env_time_s, model.num_timesteps
    while model.num_timesteps < boundary:
        k = min(chunk, boundary - model.num_timesteps)
        # one learn() call is exactly k steps of one long learn(): SB3 keeps its counters and last obs
        model.learn(k, reset_num_timesteps=False, log_interval=None)  # type: ignore[arg-type]
        if on_steps is not None:
            on_steps(k * repeat)
        if time.perf_counter() - t0 >= time_left_s:
            break
    wall, env_s = time.perf_counter() - t0, vec.env_time_s - env0
    steps = (model.num_timesteps - steps0) * repeat
    metrics = vec.summarize_window(partial=model.num_timesteps < boundary)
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
