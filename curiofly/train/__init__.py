"""The training run: the typed run config, the presets, PPO's iteration (`Trainer`), the run loop of every
algorithm (`runner.train`), evaluation and the ``curiofly train`` command line."""

from curiofly.train.config import OutputConfig, PPOAlgo, SACAlgo, TrainConfig
from curiofly.train.presets import PRESETS, Preset, preset_config

__all__ = ["PRESETS", "OutputConfig", "PPOAlgo", "Preset", "SACAlgo", "TrainConfig", "preset_config"]
