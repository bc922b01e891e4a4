"""A small stand-in for the batched task env (same contract as ``curiofly.envs.make_env``).

A point mass that the first three action entries accelerate; the goal is the origin at z = 1.5. It
crashes when it leaves a 4 m box (r = -10), succeeds after `hold` steps within 0.4 m of the goal
(r = +50), and is truncated at `time_limit`.
"""

from __future__ import annotations

import pytest
import torch

from curiofly.envs.reward import REWARD_TERMS

GOAL = torch.tensor([0.0, 0.0, 1.5])


class FakeEnv:
    """Batched point-mass env with the make_env contract (obs 38, act 4, auto reset, info keys)."""

    obs_dim = 38
    act_dim = 4

    def __init__(self, num_envs: int = 4, seed: int = 0, time_limit: int = 40, hold: int = 5) -> None:
        self.num_envs = num_envs
        self.device = torch.device("cpu")
        self.dtype = torch.float32
        self.config = None
        self.time_limit, self.hold = time_limit, hold
        self.gen = torch.Generator().manual_seed(seed)
        self.visitation = torch.zeros(200, 200, dtype=torch.long)
        self.steps_taken = 0
        n = num_envs
        self.pos = torch.zeros(n, 3)
        self.vel = torch.zeros(n, 3)
        self.t = torch.zeros(n, dtype=torch.long)
        self.inside = torch.zeros(n, dtype=torch.long)
        self.ret = torch.zeros(n)
        self.err = torch.zeros(n, 3)

    def reset_visitation(self) -> None:
        self.visitation.zero_()

    def _spawn(self, mask: torch.Tensor) -> None:
        fresh = GOAL + (torch.rand(self.num_envs, 3, generator=self.gen) * 2 - 1) * 1.5
        m = mask[:, None]
        self.pos = torch.where(m, fresh, self.pos)
        self.vel = torch.where(m, torch.zeros_like(self.vel), self.vel)
        for name in ("t", "inside"):
            setattr(self, name, torch.where(mask, torch.zeros_like(getattr(self, name)), getattr(self, name)))
        self.ret = torch.where(mask, torch.zeros_like(self.ret), self.ret)
        self.err = torch.where(m, torch.zeros_like(self.err), self.err)

    def _obs(self) -> torch.Tensor:
        obs = torch.zeros(self.num_envs, 38)
        obs[:, 0:3] = self.pos
        obs[:, 3:6] = self.vel
        obs[:, 9] = obs[:, 13] = obs[:, 17] = 1.0
        obs[:, 28:30] = -self.pos[:, :2] + 3.0  # one fake obstacle at (3, 3)
        obs[:, 30] = obs[:, 28:30].norm(dim=-1)
        obs[:, 37] = (self.pos - GOAL).norm(dim=-1)
        return obs

    def reset(self, seed: int | None = None):
        if seed is not None:
            self.gen.manual_seed(seed)
        self._spawn(torch.ones(self.num_envs, dtype=torch.bool))
        return self._obs(), {}

    def step(self, actions: torch.Tensor):
        a = actions.clamp(-1, 1)
        self.vel = 0.8 * self.vel + 0.1 * a[:, :3]
        self.pos = self.pos + self.vel
        self.t += 1
        err = (self.pos - GOAL).abs()
        self.err += err
        dist = err.norm(dim=-1)
        self.inside += (dist < 0.4).long()
        crashed = (self.pos - GOAL).abs().max(-1).values > 4.0
        success = (self.inside >= self.hold) & ~crashed
        terminated = crashed | success
        truncated = (self.t >= self.time_limit) & ~terminated
        r_pos = -0.1 * dist
        reward = torch.where(crashed, torch.tensor(-10.0), torch.where(success, torch.tensor(50.0), r_pos))
        self.ret += reward
        done = terminated | truncated
        final = self._obs()
        length = self.t.float()
        episode = {
            "done": done,
            "return": self.ret.clone(),
            "length": length,
            "crashed": crashed.float(),
            "crash_reason": crashed.long(),
            "obstacle_hit": torch.zeros(self.num_envs),
            "success": success.float(),
            "err_x": self.err[:, 0] / length,
            "err_y": self.err[:, 1] / length,
            "err_z": self.err[:, 2] / length,
            "err_roll": torch.zeros(self.num_envs),
            "err_pitch": torch.zeros(self.num_envs),
            "err_yaw": torch.zeros(self.num_envs),
            "dist_goal": dist,
            "dist_obstacles": final[:, 30],
        }
        zeros = torch.zeros(self.num_envs)
        terms = {k: zeros for k in REWARD_TERMS} | {"r_pos": r_pos}
        ix = ((self.pos[:, :2] + 10) / 0.1).long().clamp(0, 199)
        self.visitation.index_put_(
            (ix[:, 0], ix[:, 1]), torch.ones(self.num_envs, dtype=torch.long), accumulate=True
        )
        self.steps_taken += self.num_envs
        self._spawn(done)
        info = {"final_obs": final, "reward_terms": terms, "episode": episode}
        return self._obs(), reward, terminated, truncated, info


@pytest.fixture
def fake_env_cls():
    """The FakeEnv class (tests build it with their own N)."""
    return FakeEnv


def _patch_build_env(monkeypatch, env_cls):
    """Make `curiofly.train.trainer.build_env` (used by train and eval) build ``env_cls`` envs."""
    import curiofly.train.trainer as trainer

    def build(cfg, num_envs=None, seed=None, compile=None, pool_size=None):
        return env_cls(cfg.num_envs if num_envs is None else num_envs, cfg.seed if seed is None else seed)

    monkeypatch.setattr(trainer, "build_env", build)
    return build


@pytest.fixture
def patch_build_env(monkeypatch):
    """Make `curiofly.train.trainer.build_env` (used by train and eval) build FakeEnvs."""
    return _patch_build_env(monkeypatch, FakeEnv)


class OutcomeEnv(FakeEnv):
    """FakeEnv whose episodes end the same way every time, by copy: copy c % 4 = 0 succeeds (+50) at
    its 3rd step, 1 crashes (altitude, -10) at its 2nd, 2 hits an obstacle (-10) at its 2nd, 3 is
    truncated at its 4th. Evaluation rates over whole rounds of the four are exact."""

    LENGTH = (3, 2, 2, 4)

    def reset(self, seed: int | None = None):
        self.k = torch.zeros(self.num_envs, dtype=torch.long)
        self.ret2 = torch.zeros(self.num_envs)
        return super().reset(seed)

    def step(self, actions: torch.Tensor):
        obs, _, _, _, info = super().step(actions)  # moves, counts, auto-resets on its own ends
        n = self.num_envs
        kind = torch.arange(n) % 4
        self.k = self.k + 1
        ends = self.k >= torch.tensor(self.LENGTH)[kind]
        success = ends & (kind == 0)
        crashed = ends & ((kind == 1) | (kind == 2))
        hit = ends & (kind == 2)
        terminated = success | crashed
        truncated = ends & (kind == 3)
        reward = torch.where(success, 50.0, torch.where(crashed, -10.0, 0.1))
        self.ret2 = self.ret2 + reward
        ep = dict(info["episode"])
        ep.update(
            done=ends, success=success.float(), crashed=crashed.float(), obstacle_hit=hit.float(),
            crash_reason=torch.where(hit, 5, torch.where(crashed, 1, 0)), length=self.k.float(),
            **{"return": self.ret2.clone()},
        )  # fmt: skip
        self.k = torch.where(ends, 0, self.k)
        self.ret2 = torch.where(ends, 0.0, self.ret2)
        return obs, reward, terminated, truncated, {**info, "episode": ep}


@pytest.fixture
def patch_outcome_env(monkeypatch):
    """Make `curiofly.train.trainer.build_env` (train and eval) build OutcomeEnvs."""
    return _patch_build_env(monkeypatch, OutcomeEnv)
