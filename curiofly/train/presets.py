"""The named base configurations of ``curiofly train --preset NAME`` (and of a bare ``--task``).

A `Preset` gives a value for every component that any algorithm and task take; `preset_config` picks
the ones a run needs into its typed `TrainConfig`. SAC takes only the preset's environment (task, sim,
vehicle) and its rollout size as the metrics window, so SAC trains on the env PPO's preset builds and
logs on the same step grid; its hyperparameters stay SB3's and it runs the paper's single env.

>>> cfg = preset_config("authors", "ppo-hcm", "l2fc")
>>> cfg.algo_name, cfg.task.hold_steps, preset_config("authors", "sac", "l2fc").task.hold_steps
('ppo-hcm', 100, 200)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

from curiofly.algos.ppo_config import PPOConfig
from curiofly.algos.sac_config import SACAlgo, SACConfig
from curiofly.config import HoverConfig, L2FCConfig, SimConfig, VehicleConfig
from curiofly.curiosity.config import HCMConfig, ICMConfig
from curiofly.nets.config import NetConfig
from curiofly.train.config import OutputConfig, PPOAlgo, TrainConfig

__all__ = ["ALGOS", "PRESETS", "TASKS", "TASK_DEFAULT_PRESET", "Preset", "preset_config"]

ALGOS = ("ppo", "ppo-icm", "ppo-hcm", "sac")
"""The values of ``--algo``."""
TASKS = ("l2fc", "hover")
"""The values of ``--task``."""


@dataclass(frozen=True)
class Preset:
    """A named base configuration: the value of every component, for whichever algorithm and task."""

    task: Literal["l2fc", "hover"] = "l2fc"
    """The task when --task is not given."""
    total_steps: int = 20_000_000
    """Environment steps of a PPO run."""
    num_envs: int = 16
    """N copies of a PPO run (SAC: 1)."""
    steps_per_env: int = 1024
    """PPO's T; N * T is also SAC's metrics window."""
    horizon_reset: bool = False
    """PPO's horizon reset (`PPOAlgo.horizon_reset`)."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    net: NetConfig = field(default_factory=NetConfig)
    icm: ICMConfig = field(default_factory=ICMConfig)
    hcm: HCMConfig = field(default_factory=HCMConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    l2fc: L2FCConfig = field(default_factory=L2FCConfig)
    hover: HoverConfig = field(default_factory=HoverConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    """A PPO run's outputs (SAC: the defaults)."""
    hold_steps: tuple[tuple[str, int], ...] = ()
    """(algo, success hold) pairs where the algorithm's hold differs from the task config's."""
    task_gamma: tuple[tuple[str, float], ...] = ()
    """(task, discount) pairs where the task's PPO discount differs from ``ppo.gamma``."""


# Named base configurations. "paper" is SPEC §5 as written (the L2FC defaults). "hover-demo" is the
# README's shorter job: PPO that learns Hover on a 2-core CPU (its time: README). With the paper's values PPO
# on Hover learns to survive but never succeeds: the velocity reward (+0.3 |v| + 0.06 |w|, the authors'
# sign) pays for bobbing and drifting rather than holding still; at gamma = 0.99 hovering for ever is worth
# ~10 / (1 - gamma) = 1000, more than the +500 that ends the episode, so success is avoided (and a lower
# gamma makes the slow xy corrections not worth their tilt penalty); and a fixed sigma = 1 is too noisy to
# hold a +-0.25 m box. The changes, each one flag: no velocity reward and a success reward of 1500 (Hover's
# task config), a learned log-std starting at sigma = 0.37, and 5 epochs over 16 x 256 rollouts (cheaper,
# more frequent updates). gamma, lambda, clip, entropy, lr and the gradient clip stay the paper's.
HOVER_DEMO = Preset(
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
AUTHORS = Preset(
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
    hold_steps=(("ppo-hcm", 100),),  # the authors' PPO+HCM runs held 100 steps, the others 200
)
"""The 'authors' preset: the paper's comparison as the authors' code ran it."""

# "fast": a learner and a reward shaping that fly L2FC on a CPU (issue 12; the measurements behind each
# change are in docs/results.md, the list of departures in docs/paper-vs-code.md). The task is SPEC's:
# spawns, obstacles, dynamics, motor layer, 100 Hz, observation, crash rules and the success rule are
# untouched, and evaluation scores the task's own success rule. Each change is one flag:
# - a ground spawn (half of them) survives only at >= 90 % throttle on every motor from its first step
#   (the 20-step grace period); the climb pays step by step (progress_z 5), and on L2FC the throttle
#   pays while still on the ground (takeoff 50), where v_z is 0 and the climb term has no gradient;
# - the horizontal speed towards the goal pays (progress_xy 1) and closing in on an obstacle costs
#   (near 2 within 1 m of the hit distance): potential-like terms that pay for progress, not lingering;
# - success is worth 20,000, more than lingering near the goal (~10 / (1 - gamma) = 5,000), and on
#   L2FC gamma = 0.998 lets it be seen from the spawn: a success 15 s (1,500 steps) away is worth ~1,000
#   (at 0.995: ~11, less than one step of r_pos; at 0.99: nothing); Hover, whose spawns are within 2 m
#   of the goal, keeps 0.995 (at 0.998 its deterministic policy drifted out of bounds, docs/results.md);
#   no velocity reward (which pays for bobbing);
# - a learned state-independent log-std from sigma = 0.37 (the paper's fixed sigma = 1 on [-1, 1]
#   actions is too loud for motor-level control);
# - the collision-course features (per obstacle, the miss distance and the time of closest approach at
#   the present XY velocity) appended to the networks' input: computed from the observation, so no new
#   information, but "on course to hit it" one number away (constant, so inert, on Hover);
# - in training, each episode's obstacle slots in a random order, so that no slot has a role of its own
#   (slot 0 always holds the obstacle on the spawn-goal line); evaluation and exports keep the task's
#   order (inert on Hover, which has no obstacles);
# - 64 x 256 rollouts (the paper's 16,384 steps per update) and 5 epochs: 3x cheaper updates;
# - HCM trains every 8 updates (paper: 2), so that its training (100 Adam steps of all ten networks)
#   stays in proportion to the 3x cheaper PPO update (its speed with either schedule:
#   docs/paper-vs-code.md);
# - HCM's reward segment Γ is scaled by 500 / 20,000, so that the success it sees is the paper's +500 and
#   its bonus keeps the paper preset's proportion to r_ext (unscaled, r_int outgrew r_ext ~15x).
_FAST_SHAPING: dict[str, Any] = {
    "reward_lin_vel_weight": 0.0,
    "reward_ang_vel_weight": 0.0,
    "success_reward": 20000.0,
    "reward_progress_xy_weight": 1.0,
    "reward_progress_z_weight": 5.0,
}
FAST = Preset(
    total_steps=20_000_000,
    num_envs=64,
    steps_per_env=256,
    ppo=PPOConfig(epochs=5, gamma=0.998),
    net=NetConfig(learn_log_std=True, log_std_init=-1.0, collision_features=True, obstacle_order="shuffle"),
    hcm=HCMConfig(train_every=8, reward_segment_scale=500.0 / 20000.0),
    l2fc=L2FCConfig(
        **_FAST_SHAPING, reward_near_weight=2.0, reward_takeoff_weight=50.0, reward_wall_weight=1.0
    ),
    hover=HoverConfig(**_FAST_SHAPING),
    output=OutputConfig(checkpoint_every=50, visitation_every=50, eval_episodes=100),
    task_gamma=(("hover", 0.995),),
)
"""The 'fast' preset: a learner and reward shaping that fly L2FC on a CPU, for every algorithm."""

# "fast-long": 'fast' for runs of 24 M steps (models/l2fc is this configuration run to 32 M). Two learner
# changes that learn later but higher (docs/results.md; declared in docs/paper-vs-code.md): the range
# features (24 rays in the goal frame, each the proximity of the first obstacle along it, computed from
# the observation; inert on Hover, whose obstacle slots are empty) and a PPO clip of 0.1. With both, PPO's
# ground spawns learn the take-off after 6 M steps, so `make demo`'s 6 M budget keeps 'fast'.
FAST_LONG = dataclasses.replace(
    FAST,
    total_steps=24_000_000,
    ppo=dataclasses.replace(FAST.ppo, clip_eps=0.1),
    net=dataclasses.replace(FAST.net, range_features=24),
)
"""The 'fast-long' preset: 'fast' with the range features and a smaller clip, for runs of 24 M steps."""

PRESETS: dict[str, Preset] = {
    "paper": Preset(),
    "authors": AUTHORS,
    "hover-demo": HOVER_DEMO,
    "fast": FAST,
    "fast-long": FAST_LONG,
}
"""--preset NAME -> its `Preset`."""

TASK_DEFAULT_PRESET = {"l2fc": "paper", "hover": "hover-demo"}
"""The preset of a run that names a task but no --preset."""


def preset_config(name: str, algo: str = "ppo", task: str | None = None) -> TrainConfig:
    """The typed run config of preset ``name`` for ``algo`` on ``task`` (None: the preset's task).

    Raises:
        ValueError: for an unknown preset, algorithm or task.
    """
    if name not in PRESETS:
        raise ValueError(f"--preset must be one of {sorted(PRESETS)}, got {name!r}")
    if algo not in ALGOS:
        raise ValueError(f"--algo must be one of {list(ALGOS)}, got {algo!r}")
    p = PRESETS[name]
    task = task or p.task
    if task not in TASKS:
        raise ValueError(f"--task must be one of {list(TASKS)}, got {task!r}")
    task_config = p.l2fc if task == "l2fc" else p.hover
    hold = dict(p.hold_steps).get(algo)
    if hold is not None:
        task_config = dataclasses.replace(task_config, hold_steps=hold)
    if algo == "sac":
        sac = SACAlgo(window_steps=p.num_envs * p.steps_per_env, sac=p.sac)
        return TrainConfig(task=task_config, algo=sac, preset=name, num_envs=1, sim=p.sim, vehicle=p.vehicle)
    curiosity = {"ppo": None, "ppo-icm": p.icm, "ppo-hcm": p.hcm}[algo]
    gamma = dict(p.task_gamma).get(task)
    ppo = PPOAlgo(
        curiosity=curiosity,
        steps_per_env=p.steps_per_env,
        horizon_reset=p.horizon_reset,
        ppo=p.ppo if gamma is None else dataclasses.replace(p.ppo, gamma=gamma),
        net=p.net,
    )
    return TrainConfig(
        task=task_config,
        algo=ppo,
        preset=name,
        total_steps=p.total_steps,
        num_envs=p.num_envs,
        output=p.output,
        sim=p.sim,
        vehicle=p.vehicle,
    )
