"""Task environments: the motor command layer, L2FC and Hover, batched and as Gymnasium envs.

Importing this package (like ``import curiofly``) registers ``curiofly/L2FC-v0`` and ``curiofly/Hover-v0``
with Gymnasium.
"""

from curiofly.envs.batched import EPISODE_KEYS, METRIC_KEYS, BatchedQuadEnv, make_env
from curiofly.envs.observation import ACT_DIM, OBS_DIM, OBS_INDEX, OBS_NAMES
from curiofly.envs.reward import REWARD_TERMS
from curiofly.envs.termination import CRASH_REASONS

__all__ = [
    "ACT_DIM",
    "CRASH_REASONS",
    "EPISODE_KEYS",
    "METRIC_KEYS",
    "OBS_DIM",
    "OBS_INDEX",
    "OBS_NAMES",
    "REWARD_TERMS",
    "BatchedQuadEnv",
    "make_env",
]
