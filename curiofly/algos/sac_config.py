"""Configuration of SAC (SPEC §8): SB3's hyperparameters and SAC's part of a run.

`SACConfig` holds Stable-Baselines3's SAC hyperparameters (their defaults are SB3's, as the paper ran);
`SACAlgo` is the run config's ``algo`` for ``curiofly train --algo sac``: those, the metrics window and
what a checkpoint stores.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from curiofly.config import check_ranges, ranged

__all__ = ["SACAlgo", "SACConfig"]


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

    learning_rate: float = ranged(3e-4, "(0, inf)")
    """Adam learning rate of actor, critics and entropy coefficient (constant)."""
    buffer_size: int = ranged(1_000_000, "[1, inf)")
    """Replay buffer capacity in transitions (shared by all copies)."""
    learning_starts: int = ranged(100, "[0, inf)")
    """Env steps of uniform random actions before the first gradient step."""
    batch_size: int = ranged(256, "[1, inf)")
    """Transitions per gradient step."""
    tau: float = ranged(0.005, "(0, 1]")
    """Polyak coefficient of the target critics' soft update."""
    gamma: float = ranged(0.99, "[0, 1]")
    """Discount factor."""
    train_freq: int = ranged(1, "[1, inf)")
    """Steps of the vector env between gradient phases (each step is num_envs transitions)."""
    gradient_steps: int = ranged(1, "[-1, inf)")
    """Gradient steps per gradient phase; -1: as many as transitions collected since the last one."""
    n_steps: int = ranged(1, "[1, inf)")
    """Steps of the n-step return (1: plain one-step TD targets, SB3's default)."""
    ent_coef: str = "auto"
    """Entropy coefficient: 'auto' (learned, starting at 1), 'auto_<init>' (learned from init) or a
    fixed number such as '0.1'."""
    target_update_interval: int = ranged(1, "[1, inf)")
    """Gradient steps between soft updates of the target critics."""
    target_entropy: str = "auto"
    """Target entropy of the learned coefficient: 'auto' (-action dimension = -4) or a number."""
    use_sde: bool = False
    """Generalised state-dependent exploration instead of the Gaussian's independent noise."""
    sde_sample_freq: int = ranged(-1, "[-1, inf)")
    """With use_sde: resample the exploration matrix every this many steps (-1: once per rollout)."""
    use_sde_at_warmup: bool = False
    """With use_sde: use it instead of uniform random actions before learning_starts."""
    net_arch: tuple[int, ...] = ranged((256, 256), "[1, inf)")
    """Hidden layer widths of the actor and of each of the two critics (ReLU)."""

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.gradient_steps == 0:
            raise ValueError("SACConfig.gradient_steps must be -1 or >= 1, got 0")
        _auto_or_number(self, "ent_coef", allow_auto_init=True)
        _auto_or_number(self, "target_entropy", allow_auto_init=False)

    def sb3_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``stable_baselines3.SAC`` (besides policy, env, seed and device)."""
        kwargs = dataclasses.asdict(self)
        kwargs["ent_coef"] = _auto_or_number(self, "ent_coef", allow_auto_init=True)
        kwargs["target_entropy"] = _auto_or_number(self, "target_entropy", allow_auto_init=False)
        kwargs["policy_kwargs"] = {"net_arch": list(kwargs.pop("net_arch"))}
        return kwargs


@dataclass(frozen=True)
class SACAlgo:
    """SAC as the run's algorithm: SB3's hyperparameters, the metrics window, the checkpoint's content."""

    window_steps: int = ranged(16384, "[1, inf)")
    """Environment steps per metrics row ('iteration'): PPO's rollout size, so the curves of both
    algorithms line up (16384; on the command line the preset's PPO rollout, e.g. 4096 for hover)."""
    checkpoint_replay_buffer: bool = True
    """Store the filled part of the replay buffer in every checkpoint (needed for an exact resume; 332
    bytes per transition, so up to 332 MB at the default capacity). False: a resumed run starts with an
    empty buffer."""
    sac: SACConfig = field(default_factory=SACConfig)
    """SB3 SAC hyperparameters."""

    def __post_init__(self) -> None:
        check_ranges(self)

    @property
    def name(self) -> str:
        """The ``--algo`` of this config: 'sac'."""
        return "sac"
