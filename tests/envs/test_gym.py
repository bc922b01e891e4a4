"""Gymnasium ids: env checkers, make_vec with the vector entry point, rendering, seeding, keywords."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.vector import AutoresetMode, VectorEnv

import curiofly.envs  # noqa: F401  (registers the ids)
from curiofly.envs import REWARD_TERMS, BatchedQuadEnv

IDS = ["curiofly/L2FC-v0", "curiofly/Hover-v0"]


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_env_checker_passes(env_id: str) -> None:
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the unbounded observation Box warns by design
        gym_check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_stable_baselines3_env_checker_passes(env_id: str) -> None:
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sb3_checker.check_env(env.unwrapped, warn=False)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_spaces_are_float32_boxes(env_id: str) -> None:
    env = gym.make(env_id)
    assert env.observation_space.shape == (38,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (4,) and env.action_space.dtype == np.float32
    assert (env.action_space.low == -1).all() and (env.action_space.high == 1).all()
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (38,)


def test_reset_with_a_seed_reproduces_the_episode() -> None:
    env = gym.make("curiofly/L2FC-v0")

    def episode(seed: int) -> list[np.ndarray]:
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        out = [obs]
        for _ in range(30):
            obs, reward, *_ = env.step(env.action_space.sample())
            out += [obs, np.array(reward)]
        return out

    a, b, c = episode(3), episode(3), episode(4)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], c[0])


def test_keywords_set_config_fields_and_unknown_ones_raise() -> None:
    env = gym.make("curiofly/L2FC-v0", hold_steps=100, time_limit=50, obstacle_radius=0.3)
    cfg = env.unwrapped.config
    assert (cfg.hold_steps, cfg.time_limit, cfg.obstacle_radius) == (100, 50, 0.3)
    with pytest.raises(ValueError, match="no_such_field"):
        gym.make("curiofly/Hover-v0", no_such_field=1)
    with pytest.raises(ValueError, match="hold_steps"):
        gym.make("curiofly/Hover-v0", hold_steps=0)


def test_single_env_bad_actions_raise() -> None:
    env = gym.make("curiofly/Hover-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(4,\)"):
        env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match=r"\(4,\)"):
        env.step(np.array([0, 0, 0, np.nan], dtype=np.float32))
    with pytest.raises(ValueError, match=r"\(4,\)"):
        env.step(np.zeros(4, dtype=np.int64))


def test_single_env_episode_end_returns_the_last_observation() -> None:
    env = gym.make("curiofly/L2FC-v0", ground_spawn_probability=1.0).unwrapped
    env.reset(seed=0)
    for k in range(1, 22):
        obs, reward, term, trunc, info = env.step(np.full(4, -1.0, dtype=np.float32))
        assert term == (k == 21)
    assert reward == -10.0 and info["episode"]["crash_reason"] == 4 and info["episode"]["length"] == 21
    assert obs[2] == pytest.approx(0.1, abs=0.01)  # still on the ground: the crash state, not a new spawn
    assert set(info["reward_terms"]) == set(REWARD_TERMS)


@pytest.mark.parametrize("env_id", IDS)
def test_smoke_rgb_array_render(env_id: str) -> None:
    """Smoke test: render returns an RGB frame with something drawn on it (its content is not checked)."""
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=1)
    env.step(env.action_space.sample())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.shape[0] >= 200 and frame.std() > 5  # not blank
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_make_vec_returns_the_batched_env_as_a_vector_env(env_id: str) -> None:
    envs = gym.make_vec(env_id, num_envs=6, vectorization_mode="vector_entry_point")
    assert isinstance(envs, VectorEnv) and isinstance(envs.unwrapped.env, BatchedQuadEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert envs.observation_space.shape == (6, 38) and envs.action_space.shape == (6, 4)
    obs, info = envs.reset(seed=2)
    assert obs.shape == (6, 38) and obs.dtype == np.float32
    envs.action_space.seed(0)
    obs, reward, term, trunc, info = envs.step(envs.action_space.sample())
    assert reward.shape == term.shape == trunc.shape == (6,)
    assert term.dtype == np.bool_ and trunc.dtype == np.bool_
    assert info["final_obs"].shape == (6, 38) and info["_final_obs"].dtype == np.bool_
    assert set(info["reward_terms"]) == set(REWARD_TERMS)
    with pytest.raises(ValueError, match=r"\(6, 4\)"):
        envs.step(np.zeros((5, 4), dtype=np.float32))
    envs.close()


def test_vector_env_same_step_autoreset_and_keywords() -> None:
    envs = gym.make_vec("curiofly/L2FC-v0", num_envs=3, vectorization_mode="vector_entry_point",
                        ground_spawn_probability=1.0, compile=False)  # fmt: skip
    envs.reset(seed=0)
    for _ in range(21):
        obs, reward, term, trunc, info = envs.step(np.full((3, 4), -1.0, dtype=np.float32))
    assert term.all() and info["_final_obs"].all() and info["_episode"].all()
    assert np.allclose(info["final_obs"][:, 2], 0.1, atol=0.01)
    assert (info["episode"]["crash_reason"] == 4).all() and (info["episode"]["length"] == 21).all()
    assert np.abs(obs[:, 3:9]).max() == 0  # new episodes, at rest
    envs.close()


def test_successive_episodes_visit_every_spawn_cell_in_order() -> None:
    """Issue 10: an unseeded reset after an episode end takes the batched env's auto-reset start instead of
    drawing another (which skipped every other cell: 1, 3, 5, ...)."""
    from curiofly.envs.spawn import sector_bounds

    bounds = sector_bounds(5.0, 10.0).numpy()  # (12, 2, 2)

    def cell(xy: np.ndarray) -> int:
        inside = (bounds[:, :, 0] <= xy) & (xy <= bounds[:, :, 1])
        return int(np.flatnonzero(inside.all(axis=1))[0]) + 1

    env = gym.make("curiofly/L2FC-v0", time_limit=4)
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    cells = []
    for episode in range(24):
        if episode:
            obs, _ = env.reset()
        cells.append(cell(obs[:2]))
        done = False
        while not done:
            obs, _, term, trunc, _ = env.step(env.action_space.sample())
            done = term or trunc
    assert cells == list(range(1, 13)) * 2


def test_single_env_episodes_are_the_batched_env_episodes() -> None:
    """The single env's successive episode starts are those of `BatchedQuadEnv` N = 1 with the same seed."""
    import torch

    single = gym.make("curiofly/L2FC-v0", time_limit=3)
    batched = BatchedQuadEnv(
        single.unwrapped.config, 1, compile=False, pool_size=single.unwrapped.env.pool_size
    )
    obs_s, _ = single.reset(seed=5)
    obs_b, _ = batched.reset(seed=5)
    action = np.zeros(4, dtype=np.float32)
    for _ in range(4):
        np.testing.assert_array_equal(obs_s, obs_b[0].numpy())
        for _ in range(3):
            single.step(action)
            obs_b, *_ = batched.step(torch.from_numpy(action[None]))
        obs_s, _ = single.reset()
