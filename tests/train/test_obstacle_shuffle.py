"""`ObstacleShuffle`: the training env's obstacle slots in a random order per episode, all else unchanged."""

import itertools

import torch

from curiofly.envs import make_env
from curiofly.envs.observation import OBS_INDEX
from curiofly.nets.config import NetConfig
from curiofly.nets.obs_features import ObservationFeatures
from curiofly.train.obstacle_shuffle import ObstacleShuffle
from tests.train.configs import make_config

SLOTS = OBS_INDEX["obstacles"]


def _spied_env(n: int = 32, seed: int = 0):
    env = make_env("l2fc", num_envs=n, seed=seed, compile=False)
    seen = {}
    step, reset = env.step, env.reset

    def spy_step(actions):
        seen["step"] = step(actions)
        return seen["step"]

    def spy_reset(seed=None):
        seen["reset"] = reset(seed=seed)
        return seen["reset"]

    env.step, env.reset = spy_step, spy_reset
    return env, seen


def _triplets(obs: torch.Tensor) -> torch.Tensor:
    return obs[:, SLOTS].reshape(obs.shape[0], 3, 3)


def _assert_reordered(shown: torch.Tensor, inner: torch.Tensor, order: torch.Tensor) -> None:
    """``shown`` is ``inner`` with obstacle slot i showing inner's slot order[i]; all else equal."""
    rows = torch.arange(inner.shape[0]).unsqueeze(1)
    assert torch.equal(_triplets(shown), _triplets(inner)[rows, order])
    rest = torch.ones(inner.shape[1], dtype=torch.bool)
    rest[SLOTS] = False
    assert torch.equal(shown[:, rest], inner[:, rest])


def test_each_episode_sees_its_obstacles_in_one_random_order_and_ended_ones_keep_theirs():
    env, seen = _spied_env()
    shuffled = ObstacleShuffle(env, seed=1)
    obs, _ = shuffled.reset(seed=0)
    _assert_reordered(obs, seen["reset"][0], shuffled.order)
    orders = {tuple(o) for o in shuffled.order.tolist()}
    ended = 0
    g = torch.Generator().manual_seed(0)
    for _ in range(300):
        before = shuffled.order.clone()
        obs, _, terminated, truncated, info = shuffled.step(torch.rand(32, 4, generator=g) * 2 - 1)
        inner_obs, _, _, _, inner_info = seen["step"]
        done = terminated | truncated
        ended += int(done.sum())
        assert torch.equal(shuffled.order[~done], before[~done])  # an episode keeps its order
        _assert_reordered(obs, inner_obs, shuffled.order)  # the next episode's in its new order
        _assert_reordered(info["final_obs"], inner_info["final_obs"], before)  # an ended one in its own
        orders |= {tuple(o) for o in shuffled.order.tolist()}
    assert ended > 20  # (random motor commands crash within a few seconds)
    assert orders == set(itertools.permutations(range(3)))


def test_the_orders_resume_from_a_checkpoint():
    a = ObstacleShuffle(make_env("l2fc", num_envs=8, seed=0, compile=False), seed=3)
    a.reset(seed=0)
    actions = torch.zeros(8, 4)
    for _ in range(50):
        a.step(actions)
    b = ObstacleShuffle(make_env("l2fc", num_envs=8, seed=5, compile=False), seed=4)
    b.load_state_dict(a.state_dict())
    bare = make_env("l2fc", num_envs=8, seed=6, compile=False)
    c = ObstacleShuffle(make_env("l2fc", num_envs=8, seed=7, compile=False), seed=5)
    bare.load_state_dict(a.env.state_dict())
    c.load_state_dict(a.env.state_dict())  # a bare env's state: the env resumes, the orders start afresh
    for _ in range(100):
        shown, inner = a.step(actions)[0], c.step(actions)[0]
        assert torch.equal(shown, b.step(actions)[0])
        assert torch.equal(
            torch.sort(_triplets(inner), 1).values, torch.sort(_triplets(bare.step(actions)[0]), 1).values
        )


def test_only_training_shuffles():
    cfg = make_config(net=NetConfig(obstacle_order="shuffle"), num_envs=4, env_compile="off")
    from curiofly.train.trainer import Trainer

    trainer = Trainer(cfg)
    assert isinstance(trainer.env, ObstacleShuffle)
    features = ObservationFeatures.of(cfg.algo.net)  # what evaluation, the model folder and exports apply
    obs = torch.randn(5, 38)
    assert torch.equal(features(obs), obs)
