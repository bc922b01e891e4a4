"""Configuration of the PPO update (SPEC §5): the paper's and the authors' code's hyperparameters."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from curiofly.config import check_ranges, ranged

__all__ = ["PPOConfig"]


@dataclass(frozen=True)
class PPOConfig:
    """PPO with one or two value heads (SPEC §5); defaults are the paper's and the authors' code's."""

    gamma: float = ranged(0.99, "[0, 1]")
    """Discount factor, for both heads."""
    gae_lambda: float = ranged(0.95, "[0, 1]")
    """GAE lambda, for both heads."""
    clip_eps: float = ranged(0.2, "(0, inf)")
    """Clip range epsilon of the surrogate objective."""
    ent_coef: float = ranged(0.01, "[0, inf)")
    """Entropy bonus coefficient (a constant term while sigma is fixed)."""
    mean_bound_coef: float = ranged(0.0, "[0, inf)")
    """Weight of a cost on the Gaussian's mean beyond [-mean_bound, mean_bound]: mean_bound_coef x the
    batch mean of sum_a excess_a^2 (rl_games' bounds loss). Actions are clipped to [-1, 1], so a mean
    beyond the clip moves no executed action and gets only noise from the surrogate, while the entropy
    bonus pays for a wider sigma there at no cost; this keeps the mean where its samples are told apart.
    On L2FC a bound at the clip stops the ground spawns' take-off, which needs full throttle on every
    motor from the first step whatever the noise (docs/results.md). 0: off (the paper)."""
    mean_bound: float = ranged(1.0, "(0, inf)")
    """With mean_bound_coef > 0, the bound of the action mean beyond which it costs."""
    vf_coef: float = ranged(1.0, "[0, inf)")
    """Coefficient of each head's squared-error value loss."""
    epochs: int = ranged(15, "[1, inf)")
    """Passes over the rollout per update."""
    minibatch_size: int = ranged(512, "[1, inf)")
    """Samples per Adam step (until late_minibatch_from_step, with late_minibatch_size)."""
    late_minibatch_size: int = ranged(0, "[0, inf)")
    """Samples per Adam step from late_minibatch_from_step on: fewer, less noisy Adam steps per update
    once the policy has learnt the task (0: minibatch_size throughout, the paper)."""
    late_minibatch_from_step: int = ranged(0, "[0, inf)")
    """With late_minibatch_size, the env step (counted as --total-steps counts them) from which the
    updates take late_minibatch_size: the first update whose rollout starts there or later."""
    lr: float = ranged(3e-4, "(0, inf)")
    """Adam learning rate of the policy and the extrinsic value (constant unless anneal_lr or desired_kl)."""
    lr_int: float = ranged(3e-4, "(0, inf)")
    """Adam learning rate of the curiosity value head, which has its own optimiser."""
    adam_eps: float = ranged(1e-5, "(0, inf)")
    """Adam epsilon of both optimisers."""
    anneal_lr: bool = False
    """Decay both learning rates linearly to 0 over the run (the paper: constant)."""
    anneal_lr_from: float = ranged(0.0, "[0, 1)")
    """With anneal_lr, the fraction of the run's iterations that keep the full rates before the linear
    decay to 0 starts (0: decay from the first iteration)."""
    desired_kl: float = ranged(0.0, "[0, inf)")
    """Adapt both learning rates to the policy's drift (RSL-RL's 'adaptive' schedule): before each
    minibatch step, divide them by 1.5 when the approximate KL from the rollout's policy exceeds
    2 x desired_kl, multiply them by 1.5 when it is below desired_kl / 2, keeping lr in [1e-5, 1e-2]
    (lr_int keeps its ratio to lr). The rate carries over from update to update. 0: off (the paper:
    constant). Not with anneal_lr."""
    grad_clip: Literal["per-tensor", "global", "none"] = "per-tensor"
    """'per-tensor': each parameter tensor's gradient clipped to max_grad_norm separately (the authors'
    code) [choice]; 'global': one norm over each optimiser's parameters; 'none'."""
    max_grad_norm: float = ranged(0.05, "(0, inf)")
    """Norm bound of the gradient clip."""
    reward_scale: float = ranged(1.0, "(0, inf)")
    """Multiply both heads' rewards by this before GAE, so the value heads fit returns of order 1-100
    rather than 10^3-10^4 (advantages are standardised anyway). Both heads alike, so r_int keeps its
    proportion to r_ext; a curiosity module still reads the raw r_ext. Logged returns stay raw. 1: the
    paper."""
    norm_adv: bool = True
    """Standardise the policy advantages over each update's batch."""
    proximal_clip: bool = False
    """Steps held over from the previous rollout (each copy's last L steps, where the curiosity module
    has a lookahead L: HCM's complete bonus) enter the update with the ratio and its clip taken against
    the policy at the update's start, π_prox, and their advantage weighted by π_prox / π_behaviour
    (decoupled PPO, Hilton et al. 2021). Off (the paper's PPO): their ratio runs from the policy that
    sampled them, one update older, so much of the held-over data starts the update outside the clip.
    Steps this rollout sampled are the same either way (π_prox is their behaviour policy)."""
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
        check_ranges(self)
        if self.desired_kl > 0 and self.anneal_lr:
            raise ValueError("PPOConfig.desired_kl > 0 (an adaptive learning rate) excludes anneal_lr")
        if self.anneal_lr_from > 0 and not self.anneal_lr:
            raise ValueError("PPOConfig.anneal_lr_from > 0 needs anneal_lr (it says when the decay starts)")
        if self.late_minibatch_from_step > 0 and not self.late_minibatch_size:
            raise ValueError(
                "PPOConfig.late_minibatch_from_step > 0 needs late_minibatch_size (the size it switches to)"
            )
        if self.grad_clip not in ("per-tensor", "global", "none"):
            raise ValueError(
                f"PPOConfig.grad_clip must be 'per-tensor', 'global' or 'none', got {self.grad_clip!r}"
            )
        if self.success_delta not in ("standard", "authors"):
            raise ValueError(
                f"PPOConfig.success_delta must be 'standard' or 'authors', got {self.success_delta!r}"
            )
