"""`make_config`: a typed `TrainConfig` from the flat keywords the tests read best (as the CLI's flags)."""

from __future__ import annotations

import dataclasses
from typing import Any

from curiofly.config import HoverConfig, L2FCConfig
from curiofly.train.config import PPOAlgo, TrainConfig

_PPO_FIELDS = {f.name for f in dataclasses.fields(PPOAlgo)}


def make_config(task: str = "l2fc", **kw: Any) -> TrainConfig:
    """PPO's `TrainConfig` from flat keywords: ``task`` 'l2fc' | 'hover' (its config as ``l2fc=`` /
    ``hover=``), PPOAlgo's fields (``steps_per_env``, ``ppo``, ``net``, ``curiosity``, ...) and the common
    ones."""
    algo = PPOAlgo(**{k: kw.pop(k) for k in list(kw) if k in _PPO_FIELDS})
    task_config = kw.pop(task, None) or (L2FCConfig() if task == "l2fc" else HoverConfig())
    kw.pop("l2fc", None), kw.pop("hover", None)
    return TrainConfig(task=task_config, algo=algo, **kw)
