"""The PPO update split over two threads: the policy's minibatch steps on one, the value heads' on the other.

PPO's loss is a sum of per-network terms (the surrogate and entropy need only the policy and its
log-std, each squared error only its value head), and the per-tensor clip and Adam act on each tensor
alone. So the policy and the value heads can take all of an update's minibatch steps apart, over the
same minibatches in the same order, and every parameter takes exactly the steps it takes in one
thread; the two threads meet once per update, not per minibatch. What couples them is refused
(`split_update_blocker`): a global gradient norm over the policy and V, a learning rate set from the
policy's KL minibatch by minibatch.

Each share's whole loop is one TorchScript call (`FusedPPOStep.steps`), which runs without Python's
GIL: two Python threads stepping op by op serialise on it, since at these sizes an operator's Python
overhead is as long as its kernel (docs/performance.md, "The update on two threads").
"""

from __future__ import annotations

import weakref
from concurrent.futures import ThreadPoolExecutor

import torch
from torch import Tensor, nn

from curiofly.algos.ppo_config import PPOConfig
from curiofly.algos.ppo_fused import AdamHyper, AdamTensors, FusedPPOStep
from curiofly.nets.actor_critic import ActorCritic

__all__ = ["SplitUpdate", "split_update_blocker"]


def split_update_blocker(cfg: PPOConfig, device: torch.device) -> str:
    """Why the update cannot be split over two threads with these settings ('' where it can)."""
    if device.type != "cpu":
        return f"runs on {device.type}, not the CPU"
    if not cfg.fused_update:
        return "--ppo.no-fused-update runs the autograd reference"
    if cfg.compile_update:
        return "--ppo.compile-update compiles the one-thread step"
    if cfg.grad_clip == "global":
        return "--ppo.grad-clip global clips the policy's and V's gradients by one norm"
    if cfg.desired_kl > 0:
        return "--ppo.desired-kl sets the values' learning rate from the policy's KL of each minibatch"
    return ""


class SplitUpdate:
    """The policy's share of every update on the calling thread, the value heads' on a worker thread.

    Args:
        model: the networks (float32 masters; the shares hold their own low-precision copies).
        cfg: PPO's hyperparameters (`split_update_blocker` must find nothing).
        matmul_dtype: the hidden layers' matmul dtype.
        device: the model's device.
    """

    def __init__(self, model: ActorCritic, cfg: PPOConfig, matmul_dtype: torch.dtype, device: torch.device):
        blocker = split_update_blocker(cfg, device)
        if blocker:
            raise ValueError(f"PPO update_threads=2: the update cannot be split, the run {blocker}")
        self.cfg = cfg
        self.shares = [
            FusedPPOStep.for_config(model, matmul_dtype, cfg, nets=nets) for nets in ("policy", "values")
        ]
        log_std = model.log_std
        self._log_std_grad = torch.zeros_like(log_std) if isinstance(log_std, nn.Parameter) else None
        self._worker = ThreadPoolExecutor(
            1, "ppo-values", initializer=torch.set_num_threads, initargs=(torch.get_num_threads(),)
        )
        weakref.finalize(self, self._worker.shutdown, wait=False)  # (its idle thread ends with this)

    def _groups(self, share: int, plan: list) -> tuple[list[AdamTensors], list[AdamHyper]]:
        """A share's part of `PPO`'s Adam plan, per set of hyperparameters, with its gradient buffers."""
        step = self.shares[share]
        grad_of = {id(p): step.grad_of(p) for p in step.params}
        if share == 0 and self._log_std_grad is not None:
            grad_of[id(step.model.log_std)] = self._log_std_grad
        tensors, hyper = [], []
        for params, exp_avgs, exp_avg_sqs, steps, group in plan:
            mine = [i for i, p in enumerate(params) if id(p) in grad_of]
            if mine:
                pick = [params[i] for i in mine]
                tensors.append((pick, [grad_of[id(p)] for p in pick], [exp_avgs[i] for i in mine],
                                [exp_avg_sqs[i] for i in mine], [steps[i] for i in mine]))  # fmt: skip
                beta1, beta2 = group["betas"]
                hyper.append((float(group["lr"]), float(beta1), float(beta2), float(group["eps"])))
        return tensors, hyper

    def run(
        self, packed: Tensor, plan: list, minibatch_size: int, generator: torch.Generator | None
    ) -> tuple[Tensor, int]:
        """The update's minibatch steps over ``packed`` (B, F), ``minibatch_size`` rows each, with
        `PPO`'s Adam plan (``_adam_plan``, once Adam has its state); returns the summed statistics as
        the one-thread loop of `PPO.update` sums them (5 + H + 1: the last the gradient norms) and the
        minibatch count."""
        policy_groups, value_groups = (self._groups(share, plan) for share in (0, 1))
        cfg = self.cfg
        size, mb = packed.shape[0], minibatch_size
        # iterate_packed_minibatches's permutations (the same draws), up front for both threads
        perms = [torch.randperm(size, generator=generator, device=packed.device) for _ in range(cfg.epochs)]
        picks = [perm[start : start + mb] for perm in perms for start in range(0, size, mb)]
        max_norm = cfg.max_grad_norm if cfg.grad_clip == "per-tensor" else 0.0
        policy, values = self.shares
        future = self._worker.submit(values.steps, packed, picks, None, max_norm, *value_groups)
        try:
            policy_sums, policy_sq = policy.steps(packed, picks, self._log_std_grad, max_norm, *policy_groups)
        finally:
            value_sums, value_sq = future.result()  # (the worker is waited for, whatever happened here)
        policy_sums[4] += cfg.vf_coef * value_sums.sum()  # the total loss: + vf_coef * sum of value losses
        grad_norm = (policy_sq + value_sq).sqrt().sum()  # the norm over every tensor, per minibatch
        return torch.cat((policy_sums, value_sums, grad_norm.unsqueeze(0))), len(picks)
