"""Curiosity modules: ICM (Pathak et al. 2017) and the paper's HCM, behind one interface; either may train
in a background thread (`BackgroundTraining`)."""

from __future__ import annotations

import dataclasses
from typing import Literal

import torch

from curiofly.curiosity.background import BackgroundTraining
from curiofly.curiosity.base import CuriosityBlock, CuriosityModule
from curiofly.curiosity.config import HCMConfig, ICMConfig
from curiofly.curiosity.hcm import HCM
from curiofly.curiosity.icm import ICM

__all__ = [
    "HCM",
    "BackgroundTraining",
    "ICM",
    "CuriosityBlock",
    "CuriosityModule",
    "HCMConfig",
    "ICMConfig",
    "hcm_config_for_repeat",
    "make_curiosity",
]


def hcm_config_for_repeat(config: HCMConfig, action_repeat: int) -> HCMConfig:
    """HCM's config in agent steps, for ``action_repeat`` R environment steps per agent step.

    ``segment_length`` n counts environment steps (SPEC §1): the module sees n / R observations per
    segment, and the spread's decay kappa per environment step becomes kappa^R per agent step (its 1/n
    then divides by n / R, the segment's observations).

    Raises:
        ValueError: if n / R is not an even whole number (the encoder is a stride-2 convolution).

    >>> hcm_config_for_repeat(HCMConfig(segment_length=200), 2).segment_length
    100
    """
    if not isinstance(action_repeat, int) or action_repeat < 1:
        raise ValueError(f"action_repeat must be an int >= 1, got {action_repeat!r}")
    if action_repeat == 1:
        return config
    n = config.segment_length
    if n % (2 * action_repeat):
        raise ValueError(
            f"HCMConfig.segment_length={n} counts environment steps; with action_repeat={action_repeat} "
            f"HCM sees n / {action_repeat} observations per segment, which must be even: use a multiple of "
            f"{2 * action_repeat} (the authors' 100 agent steps at repeat 2 are segment_length=200)"
        )
    return dataclasses.replace(config, segment_length=n // action_repeat, kappa=config.kappa**action_repeat)


def make_curiosity(
    kind: Literal["icm", "hcm"],
    config: ICMConfig | HCMConfig | None,
    obs_dim: int,
    act_dim: int,
    num_envs: int,
    device: str | torch.device,
    seed: int,
    action_repeat: int = 1,
    train_threads: int = 1,
) -> CuriosityModule:
    """Build the curiosity module of ``kind`` ('icm' or 'hcm'); ``config`` None takes its defaults.

    ``action_repeat`` R: environment steps per agent step, i.e. per observation the module sees. HCM's
    segment length and spread count environment steps (SPEC §1), so HCM is built on agent steps with
    `hcm_config_for_repeat`. HCM trains as ``config.background_training`` says: 'off' gives the `HCM`
    itself, 'exact' and 'overlap' the HCM wrapped in `BackgroundTraining`. ``train_threads`` (1 or 2):
    HCM's training on one thread or two (`HCM`); ICM trains on one whatever it says.

    >>> module = make_curiosity("hcm", None, obs_dim=38, act_dim=4, num_envs=16, device="cpu", seed=0)
    >>> type(module).__name__, module.mode, type(module.inner).__name__, module.config.segment_length
    ('BackgroundTraining', 'overlap', 'HCM', 100)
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
        config = hcm_config_for_repeat(config, action_repeat)
        hcm = HCM(config, obs_dim, act_dim, num_envs, device, seed, train_threads)
        mode = config.background_training
        return hcm if mode == "off" else BackgroundTraining(hcm, mode)
    raise ValueError(f"make_curiosity kind must be 'icm' or 'hcm', got {kind!r}")
