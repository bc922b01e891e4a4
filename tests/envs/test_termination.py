"""Each crash rule fires from a constructed state and no other does; grace period; crash codes."""

from __future__ import annotations

import math

import pytest
import torch

from curiofly.config import L2FCConfig
from curiofly.envs import CRASH_REASONS
from curiofly.envs.termination import crash_rules, in_goal_region, update_hold

from .conftest import place, quiet_l2fc

CFG = L2FCConfig()
HIT = 0.25 + 0.40


def rules_at(pos, roll_deg=0.0, pitch_deg=0.0, step=1, obstacle_xy=(5.0, 5.0)):
    p = torch.tensor([pos])
    d = (torch.tensor([obstacle_xy]) - p[:, :2]).norm(dim=-1, keepdim=True)  # (1, 1)
    r = crash_rules(
        p, torch.tensor([math.radians(roll_deg)]), torch.tensor([math.radians(pitch_deg)]),
        torch.tensor([step]), d, CFG, HIT,
    )  # fmt: skip
    return {name: bool(v) for name, v in r._asdict().items()}, int(r.reason())


CASES = [
    ("altitude", dict(pos=(0.0, 0.0, 5.0))),
    ("out_of_bounds", dict(pos=(10.0, 0.0, 2.0))),
    ("out_of_bounds", dict(pos=(0.0, -10.0, 2.0))),
    ("tilt", dict(pos=(0.0, 0.0, 0.4), roll_deg=80.5)),
    ("tilt", dict(pos=(0.0, 0.0, 0.3), pitch_deg=-81.0)),
    ("ground", dict(pos=(0.0, 0.0, 0.2), step=21)),
    ("obstacle", dict(pos=(1.0, 1.0, 1.5), obstacle_xy=(1.64, 1.0))),
]


@pytest.mark.parametrize(("rule", "kw"), CASES)
def test_exactly_one_rule_fires(rule, kw) -> None:
    fired, reason = rules_at(**kw)
    assert [k for k, v in fired.items() if v] == [rule]
    assert CRASH_REASONS[reason] == rule


SAFE = [
    dict(pos=(0.0, 0.0, 4.99)),
    dict(pos=(9.99, -9.99, 2.0)),
    dict(pos=(0.0, 0.0, 0.41), roll_deg=85.0),  # tilted, but above 0.4 m
    dict(pos=(0.0, 0.0, 0.3), roll_deg=79.5, pitch_deg=-79.5),
    dict(pos=(0.0, 0.0, 0.15), step=20),  # grace period: the 20th step still survives on the ground
    dict(pos=(0.0, 0.0, 0.21), step=500),
    dict(pos=(1.0, 1.0, 1.5), obstacle_xy=(1.66, 1.0)),
]


@pytest.mark.parametrize("kw", SAFE)
def test_no_rule_fires_just_inside_the_limits(kw) -> None:
    fired, reason = rules_at(**kw)
    assert not any(fired.values()) and reason == 0


def test_crash_codes_are_documented_in_order() -> None:
    assert CRASH_REASONS == {
        0: "none",
        1: "altitude",
        2: "out_of_bounds",
        3: "tilt",
        4: "ground",
        5: "obstacle",
    }


def test_lowest_code_wins_when_rules_fire_together() -> None:
    fired, reason = rules_at(pos=(10.5, 0.0, 5.5))
    assert fired["altitude"] and fired["out_of_bounds"] and reason == 1


@pytest.mark.parametrize(
    ("rule", "state"),
    [
        ("altitude", dict(pos=(0.0, 0.0, 5.2))),
        ("out_of_bounds", dict(pos=(0.0, 10.2, 2.0))),
        ("tilt", dict(pos=(0.0, 0.0, 0.3), rpy_deg=(85.0, 0.0, 0.0))),
        ("obstacle", dict(pos=(3.0, 0.0, 1.5), obstacles=[(3.5, 0.3), (-5.0, -5.0), (-6.0, 5.0)])),
    ],
)
def test_env_ends_the_episode_with_the_rule_and_minus_10(make, rule, state) -> None:
    env = make(quiet_l2fc())
    place(env, **{"rpy_deg": (0.0, 0.0, 0.0), "obstacles": [(-5, -5), (-6, 5), (6, -6)], **state})
    _, reward, term, trunc, info = env.step(torch.zeros(1, 4))
    ep = info["episode"]
    assert term.item() and not trunc.item() and reward.item() == -10.0
    assert ep["done"].item() and ep["crashed"].item() and not ep["success"].item()
    assert CRASH_REASONS[int(ep["crash_reason"])] == rule
    assert ep["obstacle_hit"].item() == (rule == "obstacle")


def test_minimum_throttle_from_a_ground_spawn_crashes_at_step_21(make) -> None:
    """The ground rule through the env: the grace period's 20 steps survive, the 21st crashes (-10)."""
    env = make(quiet_l2fc(ground_spawn_probability=1.0))
    for k in range(1, 22):
        _, reward, term, trunc, info = env.step(torch.full((1, 4), -1.0))
        assert term.item() == (k == 21) and not trunc.item()
    assert reward.item() == -10.0 and info["episode"]["crashed"].item()
    assert (
        int(info["episode"]["length"]) == 21
        and CRASH_REASONS[int(info["episode"]["crash_reason"])] == "ground"
    )


def test_goal_region_uses_abs_yaw_error_and_strict_bounds() -> None:
    pos = torch.tensor([[0.49, -0.49, 1.74], [0.5, 0.0, 1.5], [0.0, 0.0, 1.25], [0.0, 0.0, 1.5]])
    err = torch.tensor([-0.099, 0.0, 0.0, -0.1])
    assert in_goal_region(pos, err, CFG).tolist() == [True, False, False, False]


def test_hold_counts_within_the_episode_or_consecutively() -> None:
    inside = [True, True, False, True]
    hold = torch.zeros(1, dtype=torch.int64)
    cons = torch.zeros(1, dtype=torch.int64)
    seen, seen_cons = [], []
    for i in inside:
        hold = update_hold(hold, torch.tensor([i]), consecutive=False)
        cons = update_hold(cons, torch.tensor([i]), consecutive=True)
        seen.append(int(hold))
        seen_cons.append(int(cons))
    assert seen == [1, 2, 2, 3] and seen_cons == [1, 2, 0, 1]


@pytest.mark.parametrize("repeat", [1, 2])
def test_a_crash_on_the_time_limit_step_is_terminated_not_truncated(make, repeat: int) -> None:
    """terminated and truncated are never true together: the crash wins (no bootstrap)."""
    env = make(quiet_l2fc(time_limit=50, action_repeat=repeat))
    place(env, pos=(0.0, 0.0, 5.5), rpy_deg=(0.0, 0.0, 0.0), step=49,
          obstacles=[(-5, -5), (-6, 5), (6, -6)])  # fmt: skip
    _, reward, term, trunc, info = env.step(torch.zeros(1, 4))
    assert term.item() and not trunc.item() and reward.item() == -10.0
    assert int(info["episode"]["crash_reason"]) == 1
