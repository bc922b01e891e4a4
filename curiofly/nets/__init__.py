"""The paper's networks: split-input MLP, Gaussian actor with one or two value heads, running mean/std."""

from curiofly.nets.actor_critic import ActorCritic, PolicyOutput
from curiofly.nets.normalizer import RunningMeanStd
from curiofly.nets.precision import bf16_matmul_supported, resolve_matmul_dtype
from curiofly.nets.split_mlp import SplitInputMLP, normc_

__all__ = [
    "ActorCritic",
    "PolicyOutput",
    "RunningMeanStd",
    "SplitInputMLP",
    "bf16_matmul_supported",
    "normc_",
    "resolve_matmul_dtype",
]
