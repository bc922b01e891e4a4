"""Trainer.collect writes the rollout block-wise after the loop: it must equal a step-by-step replay."""

import pytest
import torch

from curiofly.nets.config import NetConfig
from curiofly.storage.episode_stats import EpisodeStatsBuffer
from curiofly.train.config import OutputConfig, PPOConfig, TrainConfig
from curiofly.train.trainer import Trainer
from tests.train.configs import make_config


def _config(state_log_std: bool = False) -> TrainConfig:
    return make_config(
        net=NetConfig(learn_log_std=True, state_log_std=state_log_std),
        num_envs=3,
        steps_per_env=40,
        total_steps=3 * 40 * 2,
        ppo=PPOConfig(epochs=1, minibatch_size=40),
        env_compile="off",
        output=OutputConfig(tensorboard=False, progress=False),
    )


@pytest.mark.parametrize("state_log_std", [False, True])
def test_block_writes_equal_a_stepwise_replay(fake_env_cls, state_log_std):
    cfg = _config(state_log_std)
    trainer = Trainer(cfg, env=fake_env_cls(3, time_limit=9))
    trainer.iterate()  # the normaliser moves, so the second rollout normalises for real
    obs0 = trainer._obs.clone()
    state = {k: getattr(trainer.env, k).clone() for k in ("pos", "vel", "t", "inside", "ret", "err")}
    gen_state = trainer.env.gen.get_state()
    out = trainer.collect()
    buf = trainer.buffer

    replay = fake_env_cls(3, time_limit=9)  # same dynamics, restarted from the same state
    replay.reset(seed=0)
    for k, v in state.items():
        setattr(replay, k, v.clone())
    replay.gen.set_state(gen_state)
    stats = EpisodeStatsBuffer(40, 3)
    obs = obs0
    for t in range(40):
        assert torch.equal(buf.obs[t], obs), t
        next_obs, reward, terminated, truncated, info = replay.step(buf.actions[t])
        done = terminated | truncated
        assert torch.equal(buf.rewards[t], reward) and torch.equal(buf.terminated[t], terminated)
        assert torch.equal(buf.truncated[t], truncated)
        expected_next = torch.where(done[:, None], info["final_obs"], next_obs)
        assert torch.equal(buf.next_obs[t], expected_next), t
        stats.record(t, info, done)
        obs = next_obs
    assert torch.equal(trainer._obs, obs)
    assert torch.equal(stats.episode, trainer.stats.episode) and torch.equal(stats.terms, trainer.stats.terms)
    assert torch.equal(stats.done, trainer.stats.done)
    # log-probabilities: the Gaussian's around the policy mean of the normalised stored observation
    # (with a per-state sigma, that state's: after one update its offsets are not zero)
    with torch.no_grad():
        mean_obs, inv_std = (s.float() for s in trainer.obs_rms.scale())
        obs_n = ((buf.obs - mean_obs) * inv_std).clamp(-5, 5)
        mean, log_std = trainer.model.mean_and_log_std(obs_n.reshape(-1, 38))
        logp = trainer.model.log_prob(mean, buf.actions.reshape(-1, 4), log_std)
    if state_log_std:
        assert log_std.std(0).min() > 1e-4  # it varies from state to state
    assert torch.allclose(buf.logp.reshape(-1), logp, atol=1e-4)
    assert out["episode/count"] == float(stats.done.sum())
