"""Configuration of a training run (SPEC §4, §5): one `TrainConfig` whose choices are types.

``TrainConfig.task`` is an `L2FCConfig` or a `HoverConfig`; ``TrainConfig.algo`` a `PPOAlgo` (whose
``curiosity`` is None, an `ICMConfig` or an `HCMConfig`) or a `SACAlgo`. Each component's config lives
next to its code (`curiofly.algos.ppo_config`, `curiofly.nets.config`, `curiofly.curiosity.config`,
`curiofly.algos.sac_config`, `curiofly.config`); this module holds what only the run has: the common
fields, the outputs and the config.json form (`config_to_dict` / `config_from_dict`, schema
`CONFIG_VERSION`). The named base configurations are in `curiofly.train.presets`.

>>> cfg = TrainConfig(task=HoverConfig(), algo=PPOAlgo(curiosity=HCMConfig()))
>>> cfg.algo_name, cfg.task_name, cfg.num_iterations
('ppo-hcm', 'hover', 1221)
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Literal

from curiofly.algos.ppo_config import PPOConfig
from curiofly.algos.sac_config import SACAlgo, SACConfig
from curiofly.config import HoverConfig, L2FCConfig, SimConfig, VehicleConfig, check_ranges, ranged
from curiofly.curiosity.config import HCMConfig, ICMConfig
from curiofly.nets.config import NetConfig
from curiofly.runtime import check_device

__all__ = [
    "CONFIG_VERSION",
    "KINDS",
    "NetConfig",
    "OutputConfig",
    "PPOAlgo",
    "PPOConfig",
    "SACAlgo",
    "SACConfig",
    "TrainConfig",
    "config_from_dict",
    "config_to_dict",
]

CONFIG_VERSION = 2
"""Schema of config.json. 2: ``task`` and ``algo`` (and PPO's ``curiosity``) are tagged sections
(``{"kind": "l2fc", ...}``); 1 (curiofly 0.1) had ``algo`` / ``task`` strings beside every section."""


@dataclass(frozen=True)
class PPOAlgo:
    """PPO (SPEC §5): one value head, or two with a curiosity module feeding the head V_C."""

    curiosity: ICMConfig | HCMConfig | None = None
    """The curiosity module: None (plain PPO), ICM (SPEC §6) or the paper's HCM (SPEC §7)."""
    steps_per_env: int = ranged(1024, "[1, inf)")
    """T: steps each copy contributes per rollout; N * T is the rollout size (paper: 16384)."""
    horizon_reset: bool = False
    """At the start of every rollout, start a new episode in every copy on the ground with yaw 0
    (`BatchedQuadEnv.horizon_reset`), as the authors' run loop did (their "horizon" reset, SPEC §10); the
    episodes it cuts short are not reported. False (default): episodes end only by crash, success or
    the time limit."""
    retry_failed_starts: float = ranged(0.0, "[0, 1)")
    """In training, the chance that a copy whose episode failed (crash or time-out) flies the same start
    (spawn, yaw, obstacles; new motor noise) again, as its episode after next
    (`curiofly.train.start_retry`). 0 (default): every start is a fresh draw. Evaluation never retries."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO hyperparameters."""
    net: NetConfig = field(default_factory=NetConfig)
    """Network shapes and initialisation."""

    def __post_init__(self) -> None:
        check_ranges(self)
        if not isinstance(self.curiosity, (ICMConfig, HCMConfig, type(None))):
            raise TypeError(
                f"PPOAlgo.curiosity must be None, an ICMConfig or an HCMConfig, got {self.curiosity!r}"
            )
        hcm = self.curiosity if isinstance(self.curiosity, HCMConfig) else None
        if self.horizon_reset and hcm is not None and hcm.carry_over and not hcm.cross_episodes:
            raise ValueError(
                "horizon_reset is not marked as an episode end, so with hcm.carry_over the segments would "
                "cross it although hcm.cross_episodes is False: set --hcm.no-carry-over or "
                "--hcm.cross-episodes (the 'authors' preset does both)"
            )

    @property
    def name(self) -> str:
        """The ``--algo`` of this config: 'ppo', 'ppo-icm' or 'ppo-hcm'."""
        return "ppo" if self.curiosity is None else f"ppo-{KINDS[type(self.curiosity)]}"


@dataclass(frozen=True)
class OutputConfig:
    """What a run writes into its folder, and how often."""

    checkpoint_every: int = ranged(10, "[1, inf)")
    """Write a checkpoint every this many iterations (and always at the end)."""
    keep_checkpoints: int = ranged(3, "[2, inf)")
    """Keep this many most recent checkpoints (older ones are deleted); at least 2, so that `--resume` can
    fall back to the previous one if the newest is unreadable."""
    visitation_every: int = ranged(10, "[1, inf)")
    """Save the XY visitation grid of the last this-many iterations, then restart counting."""
    tensorboard: bool = True
    """Also write TensorBoard events (under tb/)."""
    progress: bool = True
    """Show a progress bar on stderr."""
    eval_episodes: int = ranged(50, "[0, inf)")
    """Episodes of the deterministic policy evaluated at the end of training (0: skip)."""
    eval_trajectories: int = ranged(4, "[0, inf)")
    """Trajectories of that evaluation saved for plotting."""

    def __post_init__(self) -> None:
        check_ranges(self)


TaskSection = L2FCConfig | HoverConfig
AlgoSection = PPOAlgo | SACAlgo


@dataclass(frozen=True)
class TrainConfig:
    """One training run: ``curiofly train --algo {ppo,ppo-icm,ppo-hcm,sac} --task {l2fc,hover} ...``."""

    task: TaskSection = field(default_factory=L2FCConfig)
    """The task: L2FC (reach the goal past three obstacles) or Hover (no obstacles, spawn near goal)."""
    algo: AlgoSection = field(default_factory=PPOAlgo)
    """The algorithm: PPO (with or without curiosity) or SB3's SAC."""
    preset: str = ""
    """The named base configuration the run started from (`curiofly.train.presets`). Recorded in
    config.json."""
    seed: int = ranged(0, "[0, inf)")
    """Seed of every random stream of the run (network init, action noise, minibatches, env)."""
    total_steps: int = ranged(20_000_000, "[1, inf)")
    """Environment steps to train for (rounded up to whole iterations). With action_repeat R, each agent
    step is R environment steps (SPEC §1)."""
    max_wall_s: float = ranged(0.0, "[0, inf)")
    """A wall-clock budget in seconds of training (iterations; accumulates over resumes): the run stops at
    the first iteration that ends past it, then checkpoints and evaluates as at total_steps. 0: none (only
    total_steps). Equal-wall-clock comparisons (SAC is far slower per step than PPO) use it."""
    num_envs: int = ranged(16, "[1, inf)")
    """N: parallel environment copies (SAC's presets: 1, the paper's single env)."""
    out: str = "runs"
    """Parent folder of the run folder."""
    name: str = ""
    """Run folder name under ``out``; empty: {task}-{algo}-s{seed}-{date}-{time}."""
    resume: str = ""
    """A run folder to continue from its last checkpoint (its config.json is the base; flags given here
    override it, e.g. a larger --total-steps)."""
    device: str = "cpu"
    """Torch device of the whole run ('cpu', 'cuda', 'cuda:1')."""
    threads: int = ranged(1, "[0, inf)")
    """torch.set_num_threads for the run; 0 leaves torch's default (all cores). Default 1: on a 2-core
    machine shared with other processes, two OpenMP threads spin against them and the update runs several
    times slower; on an idle machine --threads 2 speeds the update's matmuls up."""
    update_threads: int = ranged(0, "[0, 2]")
    """Threads of the PPO update: 1, 2 (the policy's minibatch steps on one, the value heads' on the
    other, each with ``threads`` torch threads; the same arithmetic, `curiofly.algos.ppo.PPO`), or 0
    (default): 2 where the process may use at least 2 x threads cores, the update is the hand-written
    one on the CPU and nothing else trains on a thread of its own (HCM's background training), else 1."""
    curiosity_threads: int = ranged(0, "[0, 2]")
    """Threads of HCM's scheduled training: 1, 2 (sub-modules A on a worker thread, B and the next
    minibatch draw on the training's own; the same operations, so the same numbers), or 0 (default): 2
    where the process may use at least 2 x ``threads`` cores, else 1. ICM trains on one."""
    env_compile: Literal["on", "off", "auto"] = "on"
    """torch.compile the env's step core: 'on' (several times faster steps at small N, after a one-off
    compile at the start; docs/performance.md), 'off', or 'auto' (the env's rule: on from 256 copies)."""
    flush_denormal: bool = True
    """Flush denormal floats to zero on CPU (saturated tanh units otherwise slow backward passes 10x+)."""
    keep_heap: bool = True
    """Keep freed memory in the process for the next tensors (glibc's malloc: blocks under 32 MiB from the
    heap, no trimming) instead of faulting fresh pages in for every large tensor; resident memory stays at
    its peak. No effect where the C library is not glibc (`curiofly.runtime.keep_heap`)."""
    output: OutputConfig = field(default_factory=OutputConfig)
    """Run-folder outputs (checkpoint_every and visitation_every count iterations)."""
    sim: SimConfig = field(default_factory=SimConfig)
    """Simulator time stepping."""
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    """Vehicle parameters."""

    def __post_init__(self) -> None:
        if not isinstance(self.task, (L2FCConfig, HoverConfig)):
            raise TypeError(f"TrainConfig.task must be an L2FCConfig or a HoverConfig, got {self.task!r}")
        if not isinstance(self.algo, (PPOAlgo, SACAlgo)):
            raise TypeError(f"TrainConfig.algo must be a PPOAlgo or a SACAlgo, got {self.algo!r}")
        check_ranges(self)
        check_device(self.device, available=False)  # the name; the machine's devices: when the run starts
        if self.env_compile not in ("on", "off", "auto"):
            raise ValueError(
                f"TrainConfig.env_compile must be 'on', 'off' or 'auto', got {self.env_compile!r}"
            )
        if isinstance(self.algo, SACAlgo):
            unit = self.num_envs * self.algo.sac.train_freq * self.task.action_repeat
            if self.algo.window_steps % unit:
                raise ValueError(
                    f"window_steps ({self.algo.window_steps}) must be a multiple of num_envs * "
                    f"sac.train_freq * action_repeat ({unit}), so that every metrics window ends on a "
                    "vector step"
                )

    @property
    def algo_name(self) -> str:
        """'ppo', 'ppo-icm', 'ppo-hcm' or 'sac'."""
        return self.algo.name

    @property
    def task_name(self) -> str:
        """'l2fc' or 'hover'."""
        return KINDS[type(self.task)]

    @property
    def iteration_env_steps(self) -> int:
        """Environment steps per iteration: PPO's N * T * action_repeat, SAC's metrics window."""
        if isinstance(self.algo, SACAlgo):
            return self.algo.window_steps
        return self.num_envs * self.algo.steps_per_env * self.task.action_repeat

    @property
    def num_iterations(self) -> int:
        """Iterations in the run: total_steps rounded up to whole iterations."""
        return -(-self.total_steps // self.iteration_env_steps)


KINDS: dict[type, str] = {
    L2FCConfig: "l2fc",
    HoverConfig: "hover",
    PPOAlgo: "ppo",
    SACAlgo: "sac",
    ICMConfig: "icm",
    HCMConfig: "hcm",
}
"""The tag of each choice in config.json (``"kind"``) and on the command line."""
_BY_KIND = {kind: cls for cls, kind in KINDS.items()}


# ------------------------------------------------------------------------------------- serialisation
def config_to_dict(cfg: Any) -> dict[str, Any]:
    """A (nested) config dataclass as plain JSON-ready values; each chosen section carries its
    ``"kind"``, and a `TrainConfig` the schema ``"version"``."""
    out: dict[str, Any] = {"version": CONFIG_VERSION} if isinstance(cfg, TrainConfig) else {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            section = config_to_dict(value)
            out[f.name] = {"kind": KINDS[type(value)], **section} if type(value) in KINDS else section
        else:
            out[f.name] = value
    return out


def _convert(tp: Any, value: Any) -> Any:
    origin = typing.get_origin(tp)
    if isinstance(value, dict) and "kind" in value and value["kind"] in _BY_KIND:
        data = dict(value)
        return config_from_dict(_BY_KIND[data.pop("kind")], data)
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
    """Rebuild a config dataclass ``cls`` from `config_to_dict` output; unknown keys and another schema
    version raise ValueError."""
    data = dict(data)
    if cls is TrainConfig:
        version = data.pop("version", 1)
        if version != CONFIG_VERSION:
            raise ValueError(
                f"config.json schema version {version}, this curiofly reads {CONFIG_VERSION}: the run was "
                "written by another curiofly version (0.x: no conversion; retrain or use that version)"
            )
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown config keys {sorted(unknown)}")
    kwargs = {k: _convert(hints[k], v) for k, v in data.items()}
    return cls(**kwargs)
