"""Curiosity modules: ICM (Pathak et al. 2017) and the paper's HCM, behind one interface."""

from __future__ import annotations

from typing import Literal

import torch

from curiofly.curiosity.base import CuriosityBlock, CuriosityModule
from curiofly.curiosity.config import HCMConfig, ICMConfig
from curiofly.curiosity.hcm import HCM
from curiofly.curiosity.icm import ICM

__all__ = [
    "HCM",
    "ICM",
    "CuriosityBlock",
    "CuriosityModule",
    "HCMConfig",
    "ICMConfig",
    "make_curiosity",
]


def make_curiosity(
    kind: Literal["icm", "hcm"],
    config: ICMConfig | HCMConfig | None,
    obs_dim: int,
    act_dim: int,
    num_envs: int,
    device: str | torch.device,
    seed: int,
) -> CuriosityModule:
    """Build the curiosity module of ``kind`` ('icm' or 'hcm'); ``config`` None takes its defaults.

    >>> module = make_curiosity("hcm", None, obs_dim=38, act_dim=4, num_envs=16, device="cpu", seed=0)
    >>> type(module).__name__, module.config.segment_length
    ('HCM', 100)
    """
    if kind == "icm":
        config = ICMConfig() if config is None else config
        if not isinstance(config, ICMConfig):
            raise TypeError(f"make_curiosity('icm', ...) needs an ICMConfig, got {type(config).__name__}")
        return ICM(config, obs_dim, act_dim, num_envs, device, seed)
    if kind == "hcm":
        config = HCMConfig() if config is None else config
        if not isinstance(config, HCMConfig):
            raise TypeError(f"make_curiosity('hcm', ...) needs an HCMConfig, got {type(config).__name__}")
        return HCM(config, obs_dim, act_dim, num_envs, device, seed)
    raise ValueError(f"make_curiosity kind must be 'icm' or 'hcm', got {kind!r}")
