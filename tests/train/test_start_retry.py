"""`FailedStartRetry`: a failed episode's start comes back as the copy's episode after next, with
probability p; successes, unknown starts and p = 0 never retry; a resume continues exactly."""

import pytest
import torch

from curiofly.envs import make_env
from curiofly.envs.core import FRESH_DIM
from curiofly.train.start_retry import FailedStartRetry
from tests.train.configs import make_config

N = 8
FALL = torch.full((N, 4), -1.0)  # no thrust: every spawn ends on the ground after the grace period


def _fly(env, steps: int) -> tuple[list[list[torch.Tensor]], list[list[bool]]]:
    """Each copy's episode starts in order (the first from the reset), and for each ended episode
    whether the env flagged it a retry, stepping ``steps`` times."""
    starts = [[row] for row in env.episode_starts()]
    flags: list[list[bool]] = [[] for _ in range(env.num_envs)]
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(FALL)
        done = terminated | truncated
        now = env.episode_starts()
        for i in done.nonzero().flatten().tolist():
            starts[i].append(now[i])
            flags[i].append(bool(info["episode"].get("retried", torch.zeros(N))[i]))
    return starts, flags


def _repeats(starts: list[list[torch.Tensor]]) -> tuple[int, int]:
    """(episodes whose start is the start of the episode two before, episodes that could be)."""
    hits = total = 0
    for rows in starts:
        for e in range(2, len(rows)):
            total += 1
            hits += bool(torch.equal(rows[e], rows[e - 2]))
    return hits, total


def test_a_failed_start_comes_back_as_the_episode_after_next_flagged_a_retry():
    env = FailedStartRetry(make_env("l2fc", num_envs=N, seed=3, compile=False), 0.999, seed=0)
    env.reset(seed=3)
    starts, flags = _fly(env, 400)  # ~13 falls of ~30 steps per copy
    hits, total = _repeats(starts)
    assert total >= N * 8
    assert hits >= total - 2  # every fall is retried (p = 0.999) ...
    for rows, ended in zip(starts, flags, strict=True):
        assert not torch.equal(rows[0], rows[1])  # ... the episode between is a fresh draw ...
        repeats = [e >= 2 and torch.equal(rows[e], rows[e - 2]) for e in range(len(ended))]
        assert ended == repeats  # ... and the ended episodes' flags name exactly the retries


def test_a_retry_chance_of_p_retries_about_p_of_the_failures_and_zero_none():
    base = make_env("l2fc", num_envs=N, seed=3, compile=False)
    base.reset(seed=3)
    assert _repeats(_fly(base, 400)[0])[0] == 0  # fresh draws never repeat
    env = FailedStartRetry(make_env("l2fc", num_envs=N, seed=3, compile=False), 0.5, seed=0)
    env.reset(seed=3)
    hits, total = _repeats(_fly(env, 400)[0])
    assert 0.3 < hits / total < 0.7


def test_a_retried_episode_begins_with_the_failed_one_s_first_observation():
    env = FailedStartRetry(make_env("l2fc", num_envs=N, seed=3, compile=False), 0.999, seed=0)
    obs, _ = env.reset(seed=3)
    firsts = [[o] for o in obs]  # each copy's episodes' first observations
    for _ in range(200):
        obs, _, terminated, truncated, _ = env.step(FALL)
        for i in (terminated | truncated).nonzero().flatten().tolist():
            firsts[i].append(obs[i])
    pairs = [(rows[e], rows[e - 2]) for rows in firsts for e in range(2, len(rows))]
    assert len(pairs) >= N * 3
    assert sum(torch.equal(a, b) for a, b in pairs) >= len(pairs) - 1  # spawn, yaw, obstacles (obs 28-37)


class _ScriptedEnv:
    """Ends every copy's episode at every step with the success flags it is given; starts are ids."""

    device = torch.device("cpu")

    def __init__(self, n: int) -> None:
        self.num_envs = n
        self.next_id = 0
        self.current = self._ids(n)
        self.queued = self._ids(n)
        self.success = torch.zeros(n, dtype=torch.bool)
        self.state = object()

    def _ids(self, n: int) -> torch.Tensor:
        ids = torch.arange(self.next_id, self.next_id + n, dtype=torch.float32)
        self.next_id += n
        return ids[:, None].expand(n, FRESH_DIM).clone()

    def reset(self, seed=None):
        return torch.zeros(self.num_envs, 1), {}

    def episode_starts(self):
        return self.current.clone()

    def set_next_starts(self, mask, starts):
        self.queued = torch.where(mask[:, None], starts, self.queued)

    def step(self, actions):
        done = torch.ones(self.num_envs, dtype=torch.bool)
        self.current, self.queued = self.queued, self._ids(self.num_envs)
        info = {"episode": {"done": done, "success": self.success.float()}}
        return torch.zeros(self.num_envs, 1), torch.zeros(self.num_envs), done, ~done, info


def test_only_failures_of_known_starts_are_retried():
    env = _ScriptedEnv(4)
    retry = FailedStartRetry(env, 0.999, seed=0)  # type: ignore[arg-type]
    retry.reset()
    first = env.current[:, 0].clone()  # the episodes that end at the first step
    env.success = torch.tensor([True, False, True, False])
    retried = [retry.step(None)[4]["episode"]["retried"].tolist() for _ in range(3)]
    # the first step's failures come back two episodes later (flagged where they end, at step 3) ...
    assert retried == [[0, 0, 0, 0], [0, 0, 0, 0], [0, 1, 0, 1]]
    assert env.current[1, 0] != first[1]  # (the episode after a retry is fresh)
    env = _ScriptedEnv(4)  # a resume from a run without retries: no start is known yet
    retry = FailedStartRetry(env, 0.999, seed=0)  # type: ignore[arg-type]
    retry.reset()
    retry._known[:] = False
    first = env.current[:, 0].clone()
    retry.step(None)
    assert not any(q in first for q in env.queued[:, 0])


def test_resume_continues_exactly_and_a_bare_env_state_starts_unknown():
    def build():
        return FailedStartRetry(make_env("l2fc", num_envs=N, seed=3, compile=False), 0.5, seed=0)

    a = build()
    a.reset(seed=3)
    _fly(a, 100)
    b = build()
    b.load_state_dict(a.state_dict())
    retries = 0
    for _ in range(200):
        out_a, out_b = a.step(FALL), b.step(FALL)
        assert torch.equal(out_a[0], out_b[0])
        assert torch.equal(out_a[4]["episode"]["retried"], out_b[4]["episode"]["retried"])
        retries += int(out_a[4]["episode"]["retried"].sum())
    assert retries > 0
    bare = make_env("l2fc", num_envs=N, seed=3, compile=False)
    bare.reset(seed=3)
    c = build()
    c.load_state_dict(bare.state_dict())
    assert not bool(c._known.any())
    bare.load_state_dict(a.state_dict())  # and the retries' keys do not trouble the bare env


def test_the_env_s_start_methods_refuse_a_pool_of_one_and_an_env_never_reset():
    env = make_env("l2fc", num_envs=2, compile=False, pool_size=1)
    with pytest.raises(RuntimeError, match="reset"):
        env.episode_starts()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="at least 2 starts"):
        env.set_next_starts(torch.ones(2, dtype=torch.bool), env.episode_starts())


def test_bad_probability_and_env_are_refused_and_the_trainer_wraps_only_when_asked():
    env = make_env("l2fc", num_envs=2, compile=False)
    with pytest.raises(ValueError, match=r"retry_failed_starts must be in \[0, 1\)"):
        FailedStartRetry(env, 1.0, seed=0)
    with pytest.raises(ValueError, match="needs the batched task env"):
        FailedStartRetry(object(), 0.5, seed=0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="retry_failed_starts"):
        make_config(task="l2fc", retry_failed_starts=1.5)
    from curiofly.train.trainer import Trainer

    cfg = make_config(task="l2fc", retry_failed_starts=0.5)
    assert isinstance(Trainer(cfg).env, FailedStartRetry)
    assert not isinstance(Trainer(make_config(task="l2fc")).env, FailedStartRetry)


def test_a_trainer_with_retries_and_the_shuffle_resumes_exactly():
    from curiofly.nets.config import NetConfig
    from curiofly.train.trainer import Trainer

    cfg = make_config(
        task="l2fc", num_envs=8, steps_per_env=64, retry_failed_starts=0.5, env_compile="off",
        net=NetConfig(obstacle_order="shuffle"),
    )  # fmt: skip
    a = Trainer(cfg)
    for _ in range(3):  # past the first falls (~30 steps), so retries are pending at the save
        a.collect()
    b = Trainer(cfg)
    b.load_state_dict(a.state_dict())
    a.collect(), b.collect()
    assert torch.equal(a.buffer.obs, b.buffer.obs)
    assert torch.equal(a.stats.episode, b.stats.episode)  # (the retried column too)
