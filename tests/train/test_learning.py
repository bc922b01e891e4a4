"""The README's main job learns: PPO on Hover reaches >= 80 % deterministic success (docs/performance.md
has the time it takes)."""

import dataclasses

import pytest

from curiofly.train.config import OutputConfig
from curiofly.train.presets import preset_config
from curiofly.train.runner import train


@pytest.mark.slow
def test_hover_demo_reaches_80_percent_success(tmp_path):
    cfg = dataclasses.replace(
        preset_config("hover-demo", "ppo"),
        out=str(tmp_path),
        name="hover",
        output=OutputConfig(progress=False, tensorboard=False, checkpoint_every=100, eval_episodes=50),
    )
    result = train(cfg, echo=False)
    assert result.eval_summary is not None and result.eval_summary["success_rate"] >= 0.8
