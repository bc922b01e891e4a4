"""Configuration of the PPO update (SPEC §5): the paper's and the authors' code's hyperparameters."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from curiofly.config import check_int, check_positive

__all__ = ["PPOConfig"]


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
    reward_scale: float = 1.0
    """Multiply both heads' rewards by this before GAE, so the value heads fit returns of order 1-100
    rather than 10^3-10^4 (advantages are standardised anyway). Both heads alike, so r_int keeps its
    proportion to r_ext; a curiosity module still reads the raw r_ext. Logged returns stay raw. 1: the
    paper."""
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
    """torch.compile the fused minibatch step (with fused_update): somewhat faster updates after a
    compile at the start of the run, cached on disk for later runs (figures: docs/performance.md)."""

    def __post_init__(self) -> None:
        for name in ("gamma", "gae_lambda"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ValueError(f"PPOConfig.{name} must be in [0, 1], got {value!r}")
        check_positive(self, "clip_eps", "lr", "lr_int", "adam_eps", "max_grad_norm", "reward_scale")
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
