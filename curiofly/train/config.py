"""Configuration of a training run: networks, PPO, outputs, and the run as a whole (SPEC §4, §5).

Frozen dataclasses with a docstring on every field; ``curiofly train`` generates its flags from them.
Defaults are the paper's (SPEC §5); `PRESETS` holds the named budgets (e.g. the Hover demo).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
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
from curiofly.curiosity.config import HCMConfig, ICMConfig

__all__ = [
    "AUTHORS",
    "PRESETS",
    "NetConfig",
    "OutputConfig",
    "PPOConfig",
    "TrainConfig",
    "config_from_dict",
    "config_to_dict",
    "preset_config",
]


@dataclass(frozen=True)
class NetConfig:
    """The paper's networks (SPEC §4): policy, extrinsic value and curiosity value, split input."""

    hidden: int = 256
    """Width of both hidden layers of each network."""
    split: int = 28
    """Leading observation entries (odometry + previous command) that enter the first layer; the rest
    (obstacles + goal distance) are concatenated to its output."""
    learn_log_std: bool = False
    """Learn the state-independent log-std of the Gaussian policy. False (default): sigma fixed at
    exp(log_std_init) = 1.0, as the paper (the authors' log-std never learned) [choice]."""
    log_std_init: float = 0.0
    """Initial (or, unless learned, fixed) log-std of the Gaussian policy; 0 gives sigma = 1."""
    policy_out_std: float = 0.01
    """Norm of each initial weight row of the policy's output layer (Baselines' normc(0.01))."""
    value_out_std: float = 1.0
    """Norm of each initial weight row of the value heads' output layers (Baselines' normc(1.0))."""
    matmul_dtype: Literal["auto", "float32", "bfloat16"] = "auto"
    """Dtype of each network's second-layer matmuls (90% of the FLOPs), forward and backward. 'auto'
    (default): bfloat16 where the hardware runs it natively (a CPU with AMX or AVX512-BF16, a CUDA device
    with bf16), else float32. 'bfloat16' forces it; 'float32' is the paper's precision. Weights, biases,
    tanh, losses, the gradient clip and the optimisers stay float32 either way."""
    obs_clip: float = 5.0
    """Normalised observations are clipped to +-obs_clip."""
    obs_var_floor: float = 1e-2
    """Floor of the running variance used to normalise (Baselines' RunningMeanStd)."""

    def __post_init__(self) -> None:
        check_int(self, "hidden", 1)
        check_int(self, "split", 1)
        check_positive(self, "policy_out_std", "value_out_std", "obs_clip")
        if self.matmul_dtype not in ("auto", "float32", "bfloat16"):
            raise ValueError(
                f"NetConfig.matmul_dtype must be 'auto', 'float32' or 'bfloat16', got {self.matmul_dtype!r}"
            )
        if not (math.isfinite(self.log_std_init) and -20 <= self.log_std_init <= 2):
            raise ValueError(f"NetConfig.log_std_init must be in [-20, 2], got {self.log_std_init!r}")
        if not (math.isfinite(self.obs_var_floor) and self.obs_var_floor >= 0):
            raise ValueError(f"NetConfig.obs_var_floor must be >= 0, got {self.obs_var_floor!r}")


@dataclass(frozen=True)
class PPOConfig:
    """PPO with one or two value heads (SPEC §5); defaults are the paper's and the authors' code's."""

    gamma: float = 0.99
    """Discount factor, for both heads."""
    gae_lambda: float = 0.95
    """GAE lambda, for both heads."""
    clip_eps: float = 0.2
    """Clip range epsilon of the surrogate objective."""
    ent_coef: float = 0.01
    """Entropy bonus coefficient (a constant term while sigma is fixed)."""
    vf_coef: float = 1.0
    """Coefficient of each head's squared-error value loss."""
    epochs: int = 15
    """Passes over the rollout per update."""
    minibatch_size: int = 512
    """Samples per Adam step."""
    lr: float = 3e-4
    """Adam learning rate of the policy and the extrinsic value (constant unless anneal_lr)."""
    lr_int: float = 3e-4
    """Adam learning rate of the curiosity value head, which has its own optimiser."""
    adam_eps: float = 1e-5
    """Adam epsilon of both optimisers."""
    anneal_lr: bool = False
    """Decay both learning rates linearly to 0 over the run (the paper: constant)."""
    grad_clip: Literal["per-tensor", "global", "none"] = "per-tensor"
    """'per-tensor': each parameter tensor's gradient clipped to max_grad_norm separately (the authors'
    code) [choice]; 'global': one norm over each optimiser's parameters; 'none'."""
    max_grad_norm: float = 0.05
    """Norm bound of the gradient clip."""
    norm_adv: bool = True
    """Standardise the policy advantages over each update's batch."""
    success_delta: Literal["standard", "authors"] = "standard"
    """TD error of a success step in GAE (every head and the combined advantage). 'standard' (default):
    delta = r - V(s_t), like any termination. 'authors': delta = r alone, dropping -V(s_t), as the
    authors' GAE did (SPEC §5, §10)."""
    fused_update: bool = True
    """Compute each minibatch's gradients with the hand-written backward of `curiofly.algos.ppo_fused`
    (same loss, same gradients, several times faster on a CPU); False: `ppo_loss` + autograd, the
    reference it is tested against."""
    compile_update: bool = False
    """torch.compile the fused minibatch step (with fused_update): measured 5-7 % faster updates on a
    2-core CPU, after a compile of ~20 s at the start of the run (cached on disk for later runs)."""

    def __post_init__(self) -> None:
        for name in ("gamma", "gae_lambda"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ValueError(f"PPOConfig.{name} must be in [0, 1], got {value!r}")
        check_positive(self, "clip_eps", "lr", "lr_int", "adam_eps", "max_grad_norm")
        for name in ("ent_coef", "vf_coef"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"PPOConfig.{name} must be a finite number >= 0, got {value!r}")
        check_int(self, "epochs", 1)
        check_int(self, "minibatch_size", 1)
        if self.grad_clip not in ("per-tensor", "global", "none"):
            raise ValueError(
                f"PPOConfig.grad_clip must be 'per-tensor', 'global' or 'none', got {self.grad_clip!r}"
            )
        if self.success_delta not in ("standard", "authors"):
            raise ValueError(
                f"PPOConfig.success_delta must be 'standard' or 'authors', got {self.success_delta!r}"
            )


@dataclass(frozen=True)
class OutputConfig:
    """What a run writes into its folder, and how often."""

    checkpoint_every: int = 10
    """Write a checkpoint every this many iterations (and always at the end)."""
    keep_checkpoints: int = 3
    """Keep this many most recent checkpoints (older ones are deleted)."""
    visitation_every: int = 10
    """Save the XY visitation grid of the last this-many iterations, then restart counting."""
    tensorboard: bool = True
    """Also write TensorBoard events (under tb/)."""
    progress: bool = True
    """Show a progress bar on stderr."""
    eval_episodes: int = 50
    """Episodes of the deterministic policy evaluated at the end of training (0: skip)."""
    eval_trajectories: int = 4
    """Trajectories of that evaluation saved for plotting."""

    def __post_init__(self) -> None:
        check_int(self, "checkpoint_every", 1)
        check_int(self, "keep_checkpoints", 1)
        check_int(self, "visitation_every", 1)
        check_int(self, "eval_episodes", 0)
        check_int(self, "eval_trajectories", 0)


@dataclass(frozen=True)
class TrainConfig:
    """One training run: ``curiofly train --algo ppo --task {l2fc,hover} ...``."""

    preset: str = ""
    """Named base configuration, applied before the other flags: 'paper' (the paper's PPO on L2FC),
    'authors' (the paper's comparison as the authors' code ran it: every switch of SPEC §10 at once, see
    docs/paper-vs-code.md; its success hold follows --algo, 100 steps for ppo-hcm and 200 otherwise) or
    'hover-demo' (the README's Hover run). Empty: the task's own ('hover' -> 'hover-demo', 'l2fc' ->
    'paper'). Recorded in config.json."""
    algo: Literal["ppo", "ppo-icm", "ppo-hcm"] = "ppo"
    """Algorithm. 'ppo': plain PPO, one value head, no curiosity reward; 'ppo-icm' / 'ppo-hcm': two-head
    PPO with ICM (SPEC §6) or the paper's HCM (SPEC §7) feeding the curiosity head V_C. ('sac' is
    handled by `curiofly.algos.sac`, which has its own flags.)"""
    task: Literal["l2fc", "hover"] = "l2fc"
    """Task: 'l2fc' (reach the goal past three obstacles) or 'hover' (no obstacles, spawn near goal)."""
    seed: int = 0
    """Seed of every random stream of the run (network init, action noise, minibatches, env)."""
    total_steps: int = 20_000_000
    """Environment steps to train for (rounded up to whole rollouts). With action_repeat R, each agent
    step is R environment steps (SPEC §1)."""
    num_envs: int = 16
    """N: parallel environment copies."""
    steps_per_env: int = 1024
    """T: steps each copy contributes per rollout; N * T is the rollout size (paper: 16384)."""
    out: str = "runs"
    """Parent folder of the run folder."""
    name: str = ""
    """Run folder name under ``out``; empty: {task}-{algo}-s{seed}-{date}-{time}."""
    resume: str = ""
    """A run folder to continue from its last checkpoint (its config.json is the base; flags given here
    override it, e.g. a larger --total-steps)."""
    device: str = "cpu"
    """Torch device of the whole run ('cpu', 'cuda', 'cuda:1')."""
    threads: int = 1
    """torch.set_num_threads for the run; 0 leaves torch's default (all cores). Default 1: on a 2-core
    machine shared with other processes, two OpenMP threads spin against them and the update runs several
    times slower; on an idle machine --threads 2 speeds the update's matmuls up."""
    env_compile: Literal["on", "off", "auto"] = "on"
    """torch.compile the env's step core: 'on' (about 5x faster steps at N = 16, after a one-off
    compile of 30-60 s on CPU), 'off', or 'auto' (the env's rule: on from 256 copies)."""
    flush_denormal: bool = True
    """Flush denormal floats to zero on CPU (saturated tanh units otherwise slow backward passes 10x+)."""
    horizon_reset: bool = False
    """At the start of every rollout, start a new episode in every copy on the ground with yaw 0
    (`BatchedQuadEnv.horizon_reset`), as the authors' run loop did (their "horizon" reset, SPEC §10); the
    episodes it cuts short are not reported. False (default): episodes end only by crash, success or
    the time limit."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO hyperparameters."""
    icm: ICMConfig = field(default_factory=ICMConfig)
    """ICM configuration, used when algo is 'ppo-icm'."""
    hcm: HCMConfig = field(default_factory=HCMConfig)
    """HCM configuration, used when algo is 'ppo-hcm'."""
    net: NetConfig = field(default_factory=NetConfig)
    """Network shapes and initialisation."""
    output: OutputConfig = field(default_factory=OutputConfig)
    """Run-folder outputs."""
    l2fc: L2FCConfig = field(default_factory=L2FCConfig)
    """Task configuration used when task is 'l2fc'."""
    hover: HoverConfig = field(default_factory=HoverConfig)
    """Task configuration used when task is 'hover'."""
    sim: SimConfig = field(default_factory=SimConfig)
    """Simulator time stepping."""
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    """Vehicle parameters."""

    def __post_init__(self) -> None:
        if self.task not in ("l2fc", "hover"):
            raise ValueError(f"TrainConfig.task must be 'l2fc' or 'hover', got {self.task!r}")
        check_int(self, "total_steps", 1)
        check_int(self, "num_envs", 1)
        check_int(self, "steps_per_env", 1)
        check_int(self, "threads", 0)
        if self.env_compile not in ("on", "off", "auto"):
            raise ValueError(
                f"TrainConfig.env_compile must be 'on', 'off' or 'auto', got {self.env_compile!r}"
            )
        hcm_crosses = self.algo == "ppo-hcm" and self.hcm.carry_over and not self.hcm.cross_episodes
        if self.horizon_reset and hcm_crosses:
            raise ValueError(
                "TrainConfig.horizon_reset is not marked as an episode end, so with hcm.carry_over the "
                "segments would cross it although hcm.cross_episodes is False: set --hcm.no-carry-over or "
                "--hcm.cross-episodes (the 'authors' preset does both)"
            )

    @property
    def task_config(self) -> TaskConfig:
        """The configuration of the selected task."""
        return self.l2fc if self.task == "l2fc" else self.hover

    @property
    def rollout_size(self) -> int:
        """N * T environment steps per PPO update."""
        return self.num_envs * self.steps_per_env

    @property
    def rollout_env_steps(self) -> int:
        """Environment steps per PPO update: N * T * the task's action_repeat."""
        return self.rollout_size * self.task_config.action_repeat

    @property
    def num_iterations(self) -> int:
        """PPO updates in the run: total_steps rounded up to whole rollouts."""
        return -(-self.total_steps // self.rollout_env_steps)


# Named base configurations. "paper" is SPEC §5 as written (the L2FC defaults). "hover-demo" is the
# README's main job: PPO that learns Hover on a 2-core CPU in about 10 minutes. With the paper's values PPO
# on Hover learns to survive but never succeeds: the velocity reward (+0.3 |v| + 0.06 |w|, the authors'
# sign) pays for bobbing and drifting rather than holding still; at gamma = 0.99 hovering for ever is worth
# ~10 / (1 - gamma) = 1000, more than the +500 that ends the episode, so success is avoided (and a lower
# gamma makes the slow xy corrections not worth their tilt penalty); and a fixed sigma = 1 is too noisy to
# hold a +-0.25 m box. The changes, each one flag: no velocity reward and a success reward of 1500 (Hover's
# task config), a learned log-std starting at sigma = 0.37, and 5 epochs over 16 x 256 rollouts (cheaper,
# more frequent updates). gamma, lambda, clip, entropy, lr and the gradient clip stay the paper's.
HOVER_DEMO = TrainConfig(
    preset="hover-demo",
    task="hover",
    total_steps=3_000_000,
    steps_per_env=256,
    ppo=PPOConfig(epochs=5),
    net=NetConfig(learn_log_std=True, log_std_init=-1.0),
    hover=HoverConfig(reward_lin_vel_weight=0.0, reward_ang_vel_weight=0.0, success_reward=1500.0),
    output=OutputConfig(checkpoint_every=50, visitation_every=50, eval_episodes=50),
)

# "authors": the paper's comparison as the authors' code ran it (SPEC §10, docs/paper-vs-code.md), every
# switch at once. Task side (also SAC's): action repeat 2, actions rounded to 0.01, positions truncated to
# cm for reward and termination, their bearing and unwrapped yaw error, the signed yaw check, -10/+500
# replacing only r_pos + r_att (the rest taken at the next start), the never-restarted success counter,
# the unchecked first obstacle, the leaky obstacle accumulator; and the vehicle Gazebo flew (0.731 kg with
# RotorS's IMU link, basic.world's 10 ms physics step, so the 10 ms motor lag). Learner side: ONE env and
# 512 agent steps per update (the authors' last setting; 1024 env steps with the repeat, still > 2n = 200
# for HCM), the horizon reset at every rollout start (so no episode reaches the 3000-step time limit:
# their episodes ended only with the rollout), delta = r on success; HCM with n = 100 agent steps (200
# environment steps), segments crossing resets and no carry-over (their segments lived inside one
# rollout, so no complete bonus either), the first network of each kind setting the
# bonus, the unweighted L_I + L_F bonus, their Gamma, float32, trained in line ('exact'); the authors'
# ICM. Already the defaults: sigma fixed at 1, the per-tensor gradient clip 0.05, training every 2 updates,
# inputs rounded to 2 decimals, the 1/n spread, alpha 2.4 (= their 12 / 5 on the first networks).
_AUTHORS_TASK: dict[str, Any] = {
    "action_repeat": 2,
    "action_resolution": 0.01,
    "position_truncation": 0.01,
    "yaw_target": "authors",
    "success_yaw_signed": True,
    "terminal_reward": "authors",
    "hold_across_episodes": True,
}
AUTHORS = TrainConfig(
    preset="authors",
    num_envs=1,
    steps_per_env=512,
    horizon_reset=True,
    ppo=PPOConfig(success_delta="authors"),
    hcm=HCMConfig(
        segment_length=200,  # environment steps: their n = 100 counted agent steps, at repeat 2
        cross_episodes=True,
        carry_over=False,
        complete_bonus=False,  # within one rollout, a rollout's last steps miss their future bonus
        ensemble_average="first",
        bonus_form="code",
        reward_segment="code",
        compute_dtype="float32",
        background_training="exact",
    ),
    icm=ICMConfig(variant="authors"),
    l2fc=L2FCConfig(**_AUTHORS_TASK, obstacle_check_first=False, obstacle_accumulator="leaky"),
    hover=HoverConfig(**_AUTHORS_TASK),
    sim=SimConfig(motor_substeps=1),
    vehicle=VehicleConfig(mass=0.731),
)
"""The 'authors' preset (for --algo ppo, ppo-icm and sac; `preset_config` gives ppo-hcm's)."""

AUTHORS_HOLD_STEPS = {"ppo-hcm": 100}
"""The authors' success hold per algorithm where it is not 200 (their PPO+HCM runs used 100)."""

PRESETS: dict[str, TrainConfig] = {
    "paper": TrainConfig(preset="paper"),
    "authors": AUTHORS,
    "hover-demo": HOVER_DEMO,
}


def preset_config(name: str, algo: str | None = None) -> TrainConfig:
    """The preset ``name`` for ``algo`` (None: as stored in `PRESETS`).

    Only 'authors' depends on the algorithm: the authors' success hold was 100 steps for PPO+HCM and 200
    for PPO, PPO+ICM and SAC, so the comparison as they ran it gives HCM that advantage.

    >>> preset_config("authors", "ppo-hcm").l2fc.hold_steps, preset_config("authors", "sac").l2fc.hold_steps
    (100, 200)
    """
    if name not in PRESETS:
        raise ValueError(f"--preset must be one of {sorted(PRESETS)}, got {name!r}")
    base = PRESETS[name]
    hold = AUTHORS_HOLD_STEPS.get(algo or "") if name == "authors" else None
    if hold is None:
        return base
    return dataclasses.replace(
        base,
        l2fc=dataclasses.replace(base.l2fc, hold_steps=hold),
        hover=dataclasses.replace(base.hover, hold_steps=hold),
    )


# ------------------------------------------------------------------------------------- serialisation
def config_to_dict(cfg: Any) -> dict[str, Any]:
    """A (nested) config dataclass as plain JSON-ready values."""
    return dataclasses.asdict(cfg)


def _convert(tp: Any, value: Any) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp) and isinstance(value, dict):
        return config_from_dict(tp, value)  # type: ignore[arg-type]
    if origin is tuple and isinstance(value, (list, tuple)):
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v) for v in value)
        return tuple(_convert(a, v) for a, v in zip(args, value, strict=True))
    if origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(tp):
            if dataclasses.is_dataclass(arg) and isinstance(value, dict):
                return config_from_dict(arg, value)  # type: ignore[arg-type]
    return value


def config_from_dict(cls: type, data: dict[str, Any]) -> Any:
    """Rebuild a config dataclass ``cls`` from `config_to_dict` output; unknown keys raise ValueError."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown config keys {sorted(unknown)}")
    kwargs = {k: _convert(hints[k], v) for k, v in data.items()}
    return cls(**kwargs)
