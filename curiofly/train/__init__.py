"""The training run: config, the PPO iteration (`Trainer`), the run loop with outputs, eval and CLI."""

from curiofly.train.config import PRESETS, NetConfig, OutputConfig, PPOConfig, TrainConfig

__all__ = ["PRESETS", "NetConfig", "OutputConfig", "PPOConfig", "TrainConfig"]
