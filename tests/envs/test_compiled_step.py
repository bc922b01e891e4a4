"""The compiled step core gives the eager env's numbers (compiling takes tens of seconds: slow)."""

from __future__ import annotations

import pytest
import torch

from curiofly.config import L2FCConfig
from curiofly.envs import make_env

AUTHORS = {
    "action_resolution": 0.01, "position_truncation": 0.01, "goal_distance_obs": "xy",
    "yaw_target": "authors", "success_yaw_signed": True, "terminal_reward": "authors",
    "hold_across_episodes": True, "hold_steps": 100, "obstacle_check_first": False,
    "obstacle_accumulator": "leaky",
}  # fmt: skip
"""Every task-side switch of the authors' code (SPEC §10) at once."""


@pytest.mark.slow
@pytest.mark.parametrize(("action_repeat", "authors"), [(1, False), (2, False), (2, True)])
def test_compiled_and_eager_rollouts_agree(action_repeat: int, authors: bool) -> None:
    cfg = L2FCConfig(action_repeat=action_repeat, **(AUTHORS if authors else {}))  # type: ignore[arg-type]
    eager = make_env("l2fc", 64, seed=3, config=cfg, compile=False)
    compiled = make_env("l2fc", 64, seed=3, config=cfg, compile=True)
    obs_e, _ = eager.reset(seed=3)
    obs_c, _ = compiled.reset(seed=3)
    assert torch.equal(obs_e, obs_c)
    gen = torch.Generator().manual_seed(0)
    ended = 0
    for _ in range(120):
        a = torch.rand(64, 4, generator=gen) * 2 - 1
        oe, re, te, tre, ie = eager.step(a)
        oc, rc, tc, trc, ic = compiled.step(a)
        assert compiled.compiled
        assert torch.equal(te, tc) and torch.equal(tre, trc)
        torch.testing.assert_close(oc, oe, rtol=1e-4, atol=1e-4)
        torch.testing.assert_close(rc, re, rtol=1e-4, atol=1e-4)
        torch.testing.assert_close(ic["final_obs"], ie["final_obs"], rtol=1e-4, atol=1e-4)
        done = ie["episode"]["done"]
        assert torch.equal(done, ic["episode"]["done"])
        assert torch.equal(ie["episode"]["crash_reason"][done], ic["episode"]["crash_reason"][done])
        ended += int(done.sum())
    assert ended > 10
    assert torch.equal(eager.visitation, compiled.visitation)
