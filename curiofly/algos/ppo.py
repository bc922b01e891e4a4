"""PPO with one or two value heads (SPEC §5): clipped surrogate, entropy bonus, squared value losses.

The extrinsic value V shares the first Adam with the policy; the curiosity value V_C has its own Adam
(the paper's reason for two heads: separate rates for the two values). One backward pass of the summed
loss gives every gradient, since the three networks share no parameters.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import torch
from torch import Tensor, nn

from curiofly.algos.agent import NonFiniteError
from curiofly.algos.ppo_config import PPOConfig
from curiofly.algos.ppo_fused import FusedPPOStep, clip_per_tensor_
from curiofly.algos.ppo_split import SplitUpdate
from curiofly.nets.actor_critic import ActorCritic
from curiofly.storage.rollout import (
    Minibatch,
    TrainBatch,
    iterate_minibatches,
    iterate_packed_minibatches,
    pack_batch,
)

ADAPTIVE_LR_STEP = 1.5
"""Factor by which `PPOConfig.desired_kl`'s schedule raises or lowers the learning rates."""
ADAPTIVE_LR_RANGE = (1e-5, 1e-2)
"""Bounds of the (main) learning rate under `PPOConfig.desired_kl`'s schedule (RSL-RL's)."""

__all__ = [
    "ADAPTIVE_LR_RANGE",
    "ADAPTIVE_LR_STEP",
    "PPO",
    "LossStats",
    "clip_grad_per_tensor_",
    "clipped_surrogate",
    "explained_variance",
    "ppo_loss",
]


class LossStats(NamedTuple):
    """A minibatch's (or the update's mean) loss statistics.

    On the device they travel packed as one (5 + H + 1,) vector in this field order (`ppo_loss` and the
    fused step return the first 5 + H entries; the update appends the gradient norm), so that an update
    sums them without a host sync; `unpack` names them.
    """

    policy: float  # L^CLIP
    entropy: float  # S of the Gaussian
    approx_kl: float  # Schulman's k3 estimate of KL(pi_old || pi)
    clip_frac: float  # fraction of samples whose ratio left [1 - eps, 1 + eps]
    total: float  # the minimised loss
    value: tuple[float, ...]  # (H,) squared-error loss of each value head
    grad_norm: float  # gradient norm before clipping

    @classmethod
    def unpack(cls, vector: list[float]) -> LossStats:
        """Name the entries of a packed (5 + H + 1,) vector."""
        policy, entropy, approx_kl, clip_frac, total = vector[:5]
        return cls(policy, entropy, approx_kl, clip_frac, total, tuple(vector[5:-1]), vector[-1])


_APPROX_KL = LossStats._fields.index("approx_kl")


def clipped_surrogate(logp_new: Tensor, logp_old: Tensor, advantages: Tensor, clip_eps: float) -> Tensor:
    """L^CLIP as a loss to minimise: -mean(min(r A, clip(r, 1 - eps, 1 + eps) A)), r = pi / pi_old.

    All inputs are (B,).

    >>> clipped_surrogate(torch.tensor([0.0]), torch.tensor([0.0]), torch.tensor([2.0]), 0.2).item()
    -2.0
    """
    ratio = torch.exp(logp_new - logp_old)
    unclipped = ratio * advantages
    clipped = ratio.clamp(1.0 - clip_eps, 1.0 + clip_eps) * advantages
    return -torch.minimum(unclipped, clipped).mean()


def ppo_loss(model: ActorCritic, mb: Minibatch, cfg: PPOConfig) -> tuple[Tensor, Tensor]:
    """Total loss of one minibatch and its detached statistics.

    loss = L^CLIP - ent_coef S + vf_coef sum_h mean((V_h(s) - target_h)^2) (paper's eq. 9 plus the
    curiosity head's own squared error), plus mean_bound_coef mean_b sum_a excess^2 of the action
    mean beyond [-mean_bound, mean_bound] where mean_bound_coef > 0 (`PPOConfig`).

    Returns:
        (loss scalar, stats (5 + H,): the `LossStats` fields but the gradient norm, packed).
    """
    mean, log_std = model.mean_and_log_std(mb.obs)  # (b, A), (b, A) or (A,)
    values = model.values(mb.obs)  # (b, H)
    logp = model.log_prob(mean, mb.actions, log_std)  # (b,)
    log_ratio = logp - mb.logp_old
    policy_loss = clipped_surrogate(logp, mb.logp_old, mb.advantages, cfg.clip_eps)
    value_losses = (values - mb.returns).square().mean(0)  # (H,)
    entropy = model.entropy(log_std)
    loss = policy_loss - cfg.ent_coef * entropy + cfg.vf_coef * value_losses.sum()
    if cfg.mean_bound_coef > 0:
        excess = (mean - cfg.mean_bound).clamp(min=0.0) + (-cfg.mean_bound - mean).clamp(min=0.0)
        loss = loss + cfg.mean_bound_coef * excess.square().sum(1).mean()
    with torch.no_grad():
        ratio = log_ratio.exp()
        approx_kl = ((ratio - 1.0) - log_ratio).mean()  # Schulman's k3 estimator, always >= 0
        clip_frac = ((ratio - 1.0).abs() > cfg.clip_eps).float().mean()
        head = torch.stack((policy_loss, entropy, approx_kl, clip_frac, loss))
        stats = torch.cat((head.detach(), value_losses.detach()))
    return loss, stats


@torch.no_grad()
def clip_grad_per_tensor_(params: list[nn.Parameter], max_norm: float) -> Tensor:
    """Scale each parameter tensor's gradient to norm <= ``max_norm`` separately (TF's clip_by_norm per
    variable, as the authors' code). Returns the global norm before clipping."""
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return torch.zeros(())
    return clip_per_tensor_(grads, max_norm).square().sum().sqrt()


def explained_variance(values: Tensor, returns: Tensor) -> Tensor:
    """1 - Var[returns - values] / Var[returns] per column; values and returns (B, H) -> (H,)."""
    var_ret = returns.var(0, unbiased=False)
    ev = 1.0 - (returns - values).var(0, unbiased=False) / var_ret
    return torch.where(var_ret > 0, ev, torch.full_like(ev, float("nan")))


class PPO:
    """The PPO update for an `ActorCritic` with one or two value heads.

    With ``update_threads=2`` the update runs the policy's minibatch steps on the calling thread and
    the value heads' on a second one, over the same minibatches in the same order. The loss is a sum
    of per-network terms and the per-tensor clip and Adam act on each tensor alone, so every parameter
    takes the steps it takes in one thread (`tests/algos/test_ppo_fused.py` holds the two to each other);
    the threads meet once per update, not per minibatch. The first update of a run (before Adam has
    its state) runs in one thread.

    Args:
        model: the networks; its number of value heads decides whether the second Adam exists.
        cfg: hyperparameters.
        update_threads: 1, or 2 to split the update as above (`curiofly.algos.ppo_split`).

    >>> from curiofly.algos.ppo_config import PPOConfig
    >>> ppo = PPO(ActorCritic(num_value_heads=2), PPOConfig())
    >>> len(ppo.optimizers)
    2
    """

    def __init__(self, model: ActorCritic, cfg: PPOConfig, update_threads: int = 1) -> None:
        self.model, self.cfg = model, cfg
        device = next(model.parameters()).device
        if update_threads not in (1, 2):
            raise ValueError(f"PPO update_threads must be 1 or 2, got {update_threads!r}")
        fused = device.type in ("cpu", "cuda")
        self.main_params = list(model.main_parameters())
        self.int_params = list(model.curiosity_value_parameters())
        self.optimizers: list[torch.optim.Optimizer] = [
            torch.optim.Adam(self.main_params, lr=cfg.lr, eps=cfg.adam_eps, fused=fused)
        ]
        if self.int_params:
            self.optimizers.append(
                torch.optim.Adam(self.int_params, lr=cfg.lr_int, eps=cfg.adam_eps, fused=fused)
            )
        self.all_params = self.main_params + self.int_params
        mm = model.policy.matmul_dtype or torch.float32
        self.fused: FusedPPOStep | None = (
            FusedPPOStep.for_config(model, mm, cfg, compile=cfg.compile_update) if cfg.fused_update else None
        )
        self.split = SplitUpdate(model, cfg, mm, device) if update_threads == 2 else None

    @property
    def update_threads(self) -> int:
        """Threads the update runs on (1, or 2 with the policy and the values apart)."""
        return 1 if self.split is None else 2

    def _adam_plan(self) -> list[tuple[list[Tensor], list[Tensor], list[Tensor], list[Tensor], dict]] | None:
        """The lists `_adam_step` hands to the fused Adam kernel, one entry per distinct set of
        hyperparameters (so one entry when lr == lr_int); None until every parameter has its state
        (the first step goes through ``Optimizer.step``)."""
        plan: dict[tuple, tuple[list[Tensor], list[Tensor], list[Tensor], list[Tensor], dict]] = {}
        for opt in self.optimizers:
            for group in opt.param_groups:
                if group["amsgrad"] or group["maximize"] or group["weight_decay"] or not group["fused"]:
                    return None
                key = (group["lr"], *group["betas"], group["eps"])
                entry = plan.setdefault(key, ([], [], [], [], group))
                for p in group["params"]:
                    state = opt.state.get(p)
                    if not state:
                        return None
                    entry[0].append(p)
                    entry[1].append(state["exp_avg"])
                    entry[2].append(state["exp_avg_sq"])
                    entry[3].append(state["step"])
        return list(plan.values())

    def _adam_step(self, plan: list | None) -> None:
        """Both optimisers' steps: torch.optim.Adam(fused=True)'s arithmetic, without its per-call
        Python bookkeeping (which costs as much as the kernel at these sizes)."""
        if plan is None:
            for opt in self.optimizers:
                opt.step()
            return
        for params, exp_avgs, exp_avg_sqs, steps, group in plan:
            torch._foreach_add_(steps, 1)
            beta1, beta2 = group["betas"]
            torch._fused_adam_(params, [p.grad for p in params], exp_avgs, exp_avg_sqs, [], steps,
                               lr=group["lr"], beta1=beta1, beta2=beta2, weight_decay=0.0, eps=group["eps"],
                               amsgrad=False, maximize=False)  # fmt: skip

    def set_learning_rate(self, fraction: float) -> None:
        """Scale both optimisers' learning rates to ``fraction`` of their configured values."""
        for opt, lr in zip(self.optimizers, (self.cfg.lr, self.cfg.lr_int), strict=False):
            for group in opt.param_groups:
                group["lr"] = lr * fraction

    @property
    def learning_rate(self) -> float:
        """The main optimiser's current learning rate (lr_int follows it in proportion)."""
        return float(self.optimizers[0].param_groups[0]["lr"])

    def _adapt_learning_rate(self, approx_kl: float) -> None:
        """`PPOConfig.desired_kl`'s step: the rates follow the policy's drift since the rollout.
        The state is the optimisers' own lr (saved and restored with them), so a resumed run goes on
        with the rate it had."""
        target = self.cfg.desired_kl
        if approx_kl > 2.0 * target:
            lr = self.learning_rate / ADAPTIVE_LR_STEP
        elif approx_kl < 0.5 * target:
            lr = self.learning_rate * ADAPTIVE_LR_STEP
        else:
            return
        low, high = ADAPTIVE_LR_RANGE
        self.set_learning_rate(min(max(lr, low), high) / self.cfg.lr)

    @torch.no_grad()
    def _mean_std(self, obs: Tensor) -> float:
        """The policy's sigma, averaged over the actions (and over the batch's states with a per-state
        log-std)."""
        log_std = self.model.mean_and_log_std(obs)[1] if self.model.state_log_std else self.model.log_std
        return float(log_std.exp().mean())

    def _clip(self) -> Tensor:
        cfg = self.cfg
        if cfg.grad_clip == "per-tensor":  # per tensor: one pass over both optimisers' tensors at once
            return clip_grad_per_tensor_(self.all_params, cfg.max_grad_norm)
        norms = []
        for params in (self.main_params, self.int_params):
            if not params:
                continue
            if cfg.grad_clip == "global":
                norms.append(torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm, foreach=True))
            else:
                grads = [p.grad for p in params if p.grad is not None]
                norms.append(torch.stack(torch._foreach_norm(grads)).square().sum().sqrt())
        return torch.stack(norms).square().sum().sqrt()

    def update(
        self, batch: TrainBatch, generator: torch.Generator | None = None, minibatch_size: int | None = None
    ) -> dict[str, float]:
        """``epochs`` passes of minibatch Adam over ``batch``, ``minibatch_size`` samples per step
        (default: the config's); returns the mean statistics.

        Keys: loss/policy, loss/entropy, ppo/approx_kl, ppo/clip_frac, loss/total, loss/value
        (and loss/value_int with two heads), ppo/grad_norm (before clipping), ppo/explained_var
        (and ppo/explained_var_int), ppo/std (the Gaussian's mean sigma), ppo/minibatches, ppo/lr (the
        learning rate at the end of the update).
        """
        cfg = self.cfg
        mb_size = cfg.minibatch_size if minibatch_size is None else minibatch_size
        if mb_size < 1:
            raise ValueError(f"PPO.update: minibatch_size must be >= 1, got {mb_size}")
        heads = batch.returns.shape[1]
        adv = batch.advantages
        if cfg.norm_adv:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)  # standardised per update (Baselines ppo1)
        if batch.weights is not None:  # after standardising: w min(r A, clip(r) A) = min(r wA, clip(r) wA)
            adv = adv * batch.weights
        batch = batch._replace(advantages=adv)
        totals = torch.zeros(5 + heads + 1, device=adv.device)
        count = 0
        adaptive = cfg.desired_kl > 0
        plan = self._adam_plan() if self.fused is not None else None
        if self.split is not None and plan is not None:  # the policy's steps apart from the values'
            totals, count = self.split.run(pack_batch(batch), plan, mb_size, generator)
        elif self.fused is not None:  # hand-written backward: the same gradients, set directly
            for rows in iterate_packed_minibatches(pack_batch(batch), mb_size, cfg.epochs, generator):
                stats = self.fused(rows)
                if adaptive:
                    self._adapt_learning_rate(float(stats[_APPROX_KL]))  # (a host read per minibatch)
                grad_norm = self._clip()
                self._adam_step(plan)
                if plan is None:
                    plan = self._adam_plan()
                totals[:-1] += stats
                totals[-1] += grad_norm
                count += 1
        else:  # the reference: ppo_loss + autograd
            for mb in iterate_minibatches(batch, mb_size, cfg.epochs, generator):
                loss, stats = ppo_loss(self.model, mb, cfg)
                if adaptive:
                    self._adapt_learning_rate(float(stats[_APPROX_KL]))
                for opt in self.optimizers:
                    opt.zero_grad(set_to_none=True)
                loss.backward()
                grad_norm = self._clip()
                for opt in self.optimizers:
                    opt.step()
                totals[:-1] += stats
                totals[-1] += grad_norm
                count += 1
        # One transfer for the statistics and the finiteness check of the whole update: the mean losses
        # and gradient norm (a NaN or inf of any minibatch survives the sum) and the norm of every
        # parameter after the last step (no sync per minibatch).
        param_norms = torch.stack(torch._foreach_norm([p.detach() for p in self.all_params]))
        watched: list[float] = torch.cat((totals / max(count, 1), param_norms)).tolist()
        mean_stats = watched[: len(totals)]
        if not all(map(math.isfinite, watched)):
            raise self._non_finite(mean_stats, watched[len(totals) :])
        means = LossStats.unpack(mean_stats)
        ev = explained_variance(batch.values_old, batch.returns).tolist()
        out = {
            "loss/policy": means.policy,
            "loss/entropy": means.entropy,
            "ppo/approx_kl": means.approx_kl,
            "ppo/clip_frac": means.clip_frac,
            "loss/total": means.total,
            "loss/value": means.value[0],
            "ppo/grad_norm": means.grad_norm,
            "ppo/explained_var": ev[0],
            "ppo/std": self._mean_std(batch.obs),
            "ppo/minibatches": float(count),
            "ppo/lr": self.learning_rate,
        }
        if heads == 2:
            out["loss/value_int"] = means.value[1]
            out["ppo/explained_var_int"] = ev[1]
        return out

    def _non_finite(self, stats: list[float], param_norms: list[float]) -> NonFiniteError:
        """The first non-finite quantity of an update: a loss, the gradient norm, else a parameter."""
        heads = len(stats) - 6
        names = ["policy loss", "entropy", "approximate KL", "clip fraction", "total loss", "value loss"]
        names += ["curiosity value loss"][: heads - 1] + ["gradient norm"]
        for name, value in zip(names, stats, strict=True):
            if not math.isfinite(value):
                return NonFiniteError(name, value)
        param_names = {id(p): name for name, p in self.model.named_parameters()}
        for p, value in zip(self.all_params, param_norms, strict=True):
            if not math.isfinite(value):
                return NonFiniteError(f"parameter {param_names.get(id(p), '?')} (norm)", value)
        raise AssertionError("no non-finite value found")

    def state_dict(self) -> dict[str, Any]:
        """Both optimisers' states."""
        return {"optimizers": [opt.state_dict() for opt in self.optimizers]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what `state_dict` returned."""
        saved = state["optimizers"]
        if len(saved) != len(self.optimizers):
            raise ValueError(
                f"PPO state has {len(saved)} optimisers, this model needs {len(self.optimizers)}"
            )
        for opt, s in zip(self.optimizers, saved, strict=True):
            opt.load_state_dict(s)
