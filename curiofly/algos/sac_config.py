"""Configuration of a SAC run (SPEC §8): SB3's hyperparameters and the run's own fields.

`SACConfig` holds Stable-Baselines3's SAC hyperparameters (their defaults are SB3's, as the paper ran);
`SACTrainConfig` one ``curiofly train --algo sac`` run; `task_base` the base configuration a task gets
on the command line, so SAC trains on exactly the env PPO's preset for that task builds.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

from curiofly.config import (
    HoverConfig,
    L2FCConfig,
    SimConfig,
    TaskConfig,
    VehicleConfig,
    check_int,
    check_positive,
)
from curiofly.train.cli import TASK_PRESETS
from curiofly.train.config import OutputConfig, TrainConfig, preset_config

__all__ = ["SACConfig", "SACTrainConfig", "task_base"]


def _auto_or_number(obj: object, name: str, allow_auto_init: bool) -> str | float:
    value = getattr(obj, name)
    if value == "auto" or (allow_auto_init and isinstance(value, str) and value.startswith("auto_")):
        if value.startswith("auto_"):
            try:
                float(value[5:])
            except ValueError:
                msg = f"{type(obj).__name__}.{name}: 'auto_<init>' needs a number, got {value!r}"
                raise ValueError(msg) from None
        return value
    try:
        number = float(value)
    except (TypeError, ValueError):
        forms = "'auto', 'auto_<init>'" if allow_auto_init else "'auto'"
        raise ValueError(f"{type(obj).__name__}.{name} must be {forms} or a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ValueError(f"{type(obj).__name__}.{name} must be finite, got {value!r}")
    return number


@dataclass(frozen=True)
class SACConfig:
    """Stable-Baselines3 SAC hyperparameters; the defaults are SB3's (the paper ran them, SPEC §8)."""

    learning_rate: float = 3e-4
    """Adam learning rate of actor, critics and entropy coefficient (constant)."""
    buffer_size: int = 1_000_000
    """Replay buffer capacity in transitions (shared by all copies)."""
    learning_starts: int = 100
    """Env steps of uniform random actions before the first gradient step."""
    batch_size: int = 256
    """Transitions per gradient step."""
    tau: float = 0.005
    """Polyak coefficient of the target critics' soft update."""
    gamma: float = 0.99
    """Discount factor."""
    train_freq: int = 1
    """Steps of the vector env between gradient phases (each step is num_envs transitions)."""
    gradient_steps: int = 1
    """Gradient steps per gradient phase; -1: as many as transitions collected since the last one."""
    n_steps: int = 1
    """Steps of the n-step return (1: plain one-step TD targets, SB3's default)."""
    ent_coef: str = "auto"
    """Entropy coefficient: 'auto' (learned, starting at 1), 'auto_<init>' (learned from init) or a
    fixed number such as '0.1'."""
    target_update_interval: int = 1
    """Gradient steps between soft updates of the target critics."""
    target_entropy: str = "auto"
    """Target entropy of the learned coefficient: 'auto' (-action dimension = -4) or a number."""
    use_sde: bool = False
    """Generalised state-dependent exploration instead of the Gaussian's independent noise."""
    sde_sample_freq: int = -1
    """With use_sde: resample the exploration matrix every this many steps (-1: once per rollout)."""
    use_sde_at_warmup: bool = False
    """With use_sde: use it instead of uniform random actions before learning_starts."""
    net_arch: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor and of each of the two critics (ReLU)."""

    def __post_init__(self) -> None:
        check_positive(self, "learning_rate", "tau")
        if not (isinstance(self.gamma, (int, float)) and 0.0 <= self.gamma <= 1.0):
            raise ValueError(f"SACConfig.gamma must be in [0, 1], got {self.gamma!r}")
        if self.tau > 1:
            raise ValueError(f"SACConfig.tau must be in (0, 1], got {self.tau!r}")
        for name in ("buffer_size", "batch_size", "train_freq", "n_steps", "target_update_interval"):
            check_int(self, name, 1)
        check_int(self, "learning_starts", 0)
        check_int(self, "gradient_steps", -1)
        check_int(self, "sde_sample_freq", -1)
        _auto_or_number(self, "ent_coef", allow_auto_init=True)
        _auto_or_number(self, "target_entropy", allow_auto_init=False)
        if not self.net_arch or not all(isinstance(w, int) and w >= 1 for w in self.net_arch):
            raise ValueError(f"SACConfig.net_arch must be one or more widths >= 1, got {self.net_arch!r}")

    def sb3_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``stable_baselines3.SAC`` (besides policy, env, seed and device)."""
        kwargs = dataclasses.asdict(self)
        kwargs["ent_coef"] = _auto_or_number(self, "ent_coef", allow_auto_init=True)
        kwargs["target_entropy"] = _auto_or_number(self, "target_entropy", allow_auto_init=False)
        kwargs["policy_kwargs"] = {"net_arch": list(kwargs.pop("net_arch"))}
        return kwargs


@dataclass(frozen=True)
class SACTrainConfig:
    """One SAC run: ``curiofly train --algo sac --task {l2fc,hover} ...`` (the common flags are PPO's)."""

    algo: Literal["sac"] = "sac"
    """Algorithm: Stable-Baselines3's SAC (SPEC §8)."""
    preset: str = ""
    """PPO's preset whose environment (task config, sim, vehicle) and metrics window SAC takes, applied
    before the other flags (see `task_base`). Empty: the task's own ('hover' -> 'hover-demo', 'l2fc' ->
    'paper'). 'authors': every task-side switch of the authors' code (docs/paper-vs-code.md) with the
    success hold of 200 steps their SAC runs used, one env and a 512-step window; the learner-side switches
    (rollout size, horizon reset, GAE on success, HCM / ICM) do not apply to SAC, whose hyperparameters
    stay SB3's. Recorded in config.json."""
    task: Literal["l2fc", "hover"] = "l2fc"
    """Task: 'l2fc' (reach the goal past three obstacles) or 'hover' (no obstacles, spawn near goal)."""
    seed: int = 0
    """Seed of SB3 (networks, action noise, replay sampling) and of the env."""
    total_steps: int = 20_000_000
    """Environment steps to train for (the PPO default; rounded up to whole metrics windows)."""
    num_envs: int = 1
    """N: parallel env copies (1: the paper's single env). SB3 takes one vector step of N transitions
    per gradient phase."""
    window_steps: int = TrainConfig().rollout_size
    """Environment steps per metrics row ('iteration'): PPO's rollout size, so the curves of both
    algorithms line up (16384; on the command line the task's PPO preset's, e.g. 4096 for hover)."""
    out: str = "runs"
    """Parent folder of the run folder."""
    name: str = ""
    """Run folder name under ``out``; empty: {task}-sac-s{seed}-{date}-{time}."""
    resume: str = ""
    """A run folder to continue from its last checkpoint (its config.json is the base; flags given here
    override it, e.g. a larger --total-steps)."""
    device: str = "cpu"
    """Torch device of SB3's networks and of the env ('cpu', 'cuda', 'cuda:1')."""
    threads: int = 0
    """torch.set_num_threads for the run; 0 leaves torch's default (all cores)."""
    env_compile: Literal["on", "off", "auto"] = "on"
    """torch.compile the env's step core: 'on' (about 7x faster env steps at N = 1, after a one-off
    compile of 30-60 s on CPU), 'off', or 'auto' (the env's rule: on from 256 copies)."""
    flush_denormal: bool = True
    """Flush denormal floats to zero on CPU."""
    checkpoint_replay_buffer: bool = True
    """Store the filled part of the replay buffer in every checkpoint (needed for an exact resume; 332
    bytes per transition, so up to 332 MB at the default capacity). False: a resumed run starts with an
    empty buffer."""
    sac: SACConfig = field(default_factory=SACConfig)
    """SB3 SAC hyperparameters."""
    output: OutputConfig = field(default_factory=OutputConfig)
    """Run-folder outputs (checkpoint_every and visitation_every count metrics windows)."""
    l2fc: L2FCConfig = field(default_factory=L2FCConfig)
    """Task configuration used when task is 'l2fc'."""
    hover: HoverConfig = field(default_factory=HoverConfig)
    """Task configuration used when task is 'hover'."""
    sim: SimConfig = field(default_factory=SimConfig)
    """Simulator time stepping."""
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    """Vehicle parameters."""

    def __post_init__(self) -> None:
        if self.algo != "sac":
            raise ValueError(f"SACTrainConfig.algo must be 'sac', got {self.algo!r}")
        if self.task not in ("l2fc", "hover"):
            raise ValueError(f"SACTrainConfig.task must be 'l2fc' or 'hover', got {self.task!r}")
        for name, low in (("total_steps", 1), ("num_envs", 1), ("window_steps", 1), ("threads", 0)):
            check_int(self, name, low)
        if self.env_compile not in ("on", "off", "auto"):
            raise ValueError(
                f"SACTrainConfig.env_compile must be 'on', 'off' or 'auto', got {self.env_compile!r}"
            )
        unit = self.num_envs * self.sac.train_freq * self.task_config.action_repeat
        if self.window_steps % unit:
            raise ValueError(
                f"SACTrainConfig.window_steps ({self.window_steps}) must be a multiple of num_envs * "
                f"sac.train_freq * action_repeat ({unit}), so that every metrics window ends on a vector step"
            )

    @property
    def task_config(self) -> TaskConfig:
        """The configuration of the selected task."""
        return self.l2fc if self.task == "l2fc" else self.hover

    @property
    def num_iterations(self) -> int:
        """Metrics windows in the run: total_steps rounded up to whole windows (both in environment
        steps: with action_repeat R, SB3's timesteps are R environment steps each)."""
        return -(-self.total_steps // self.window_steps)


def task_base(task: str, preset: str | None = None) -> SACTrainConfig:
    """The base configuration of ``--task``: the environment and metrics window of PPO's preset for it.

    ``curiofly train --algo sac --task hover`` then trains on exactly the env that ``--algo ppo --task
    hover`` does (the 'hover-demo' preset's Hover reward, 4096-step rollouts) and logs on the same step
    grid; for 'l2fc' that is the paper's env and 16384 steps. ``preset`` names another of PPO's presets
    (``--preset authors``: the authors' env, 512-step windows). The SAC hyperparameters stay SB3's.
    """
    name = preset or TASK_PRESETS.get(task, "paper")
    ppo = preset_config(name, "sac")
    return SACTrainConfig(
        task=task,  # type: ignore[arg-type]  # validated by SACTrainConfig
        preset=name,
        window_steps=ppo.rollout_size,
        l2fc=ppo.l2fc,
        hover=ppo.hover,
        sim=ppo.sim,
        vehicle=ppo.vehicle,
    )
