"""With action_repeat R > 1 the step budget and HCM's n count environment steps (SPEC §1)."""

from __future__ import annotations

import pytest

from curiofly.config import HoverConfig
from curiofly.curiosity import HCMConfig, hcm_config_for_repeat, make_curiosity
from curiofly.train.config import OutputConfig, PPOConfig
from curiofly.train.trainer import Trainer
from tests.train.configs import make_config


def test_budget_counts_environment_steps() -> None:
    cfg = make_config(
        task="hover", num_envs=4, steps_per_env=8, total_steps=640, hover=HoverConfig(action_repeat=2)
    )
    assert cfg.iteration_env_steps == 64 and cfg.num_iterations == 10  # 640 / (4 x 8 x 2), not 640 / 32


def test_trainer_counts_two_environment_steps_per_agent_step() -> None:
    cfg = make_config(
        task="hover", num_envs=2, steps_per_env=8, total_steps=64, env_compile="off",
        hover=HoverConfig(action_repeat=2), ppo=PPOConfig(epochs=1, minibatch_size=8),
        output=OutputConfig(tensorboard=False, progress=False, eval_episodes=0),
    )  # fmt: skip
    trainer = Trainer(cfg)
    trainer.iterate()
    assert trainer.env_steps == 2 * 8 * 2


def test_hcm_segment_counts_environment_steps() -> None:
    agent = hcm_config_for_repeat(HCMConfig(segment_length=200, kappa=0.9), 2)
    assert agent.segment_length == 100 and agent.kappa == pytest.approx(0.81)
    module = make_curiosity("hcm", HCMConfig(train_steps=0), 38, 4, 2, "cpu", seed=0, action_repeat=2)
    assert module.config.segment_length == 50 and module.lookahead == 98
    assert hcm_config_for_repeat(HCMConfig(), 1) == HCMConfig()


@pytest.mark.parametrize("n, repeat", [(100, 3), (100, 8), (102, 4)])
def test_hcm_segment_that_does_not_split_evenly_is_refused(n: int, repeat: int) -> None:
    with pytest.raises(ValueError, match="segment_length"):
        hcm_config_for_repeat(HCMConfig(segment_length=n), repeat)
