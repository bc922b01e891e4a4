"""tools/flight_handedness.py: the shares on hand-made circles, and a short run on the shipped model."""

from __future__ import annotations

import json
import math

import pytest
import torch

from .conftest import ROOT, load_tool


def _circle(direction: float, steps: int = 400) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One vehicle on a 3 m circle round the goal, 1.5 m up, at 1.5 m/s, nose on the goal; direction +1
    is counter-clockwise seen from above. Facing the centre, a counter-clockwise circle moves to the
    vehicle's right (body -y) and a clockwise one to its left; the yaw rate has the circle's sign."""
    radius, speed = 3.0, 1.5
    rate = direction * speed / radius  # rad/s
    t = torch.arange(steps) * 0.01
    angle = rate * t
    obs = torch.zeros(steps, 1, 38)
    obs[:, 0, 0], obs[:, 0, 1], obs[:, 0, 2] = radius * torch.cos(angle), radius * torch.sin(angle), 1.5
    obs[:, 0, 4] = -direction * speed  # body frame, nose on the goal: tangential = sideways
    obs[:, 0, 3] = 0.2  # a little forward (inwards)
    obs[:, 0, 20] = rate
    obs[:, 0, 9:18] = torch.eye(3).flatten()  # level, yaw error 0
    actions = torch.zeros(steps, 1, 4)
    actions[..., 1::2] = 0.2 if direction < 0 else -0.2  # cw circling needs the ccw pair higher
    return obs, actions, torch.ones(steps, 1, dtype=torch.bool)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_a_circle_reads_as_its_own_handedness(direction: float) -> None:
    out = load_tool("flight_handedness").handedness(*_circle(direction))
    ccw = direction > 0
    assert out["sideways"] == 1.0
    assert out["left"] == (0.0 if ccw else 1.0)
    assert out["circling_ccw"] == pytest.approx(1.0 if ccw else 0.0)
    assert (out["yaw_ccw"], out["yaw_cw"]) == ((1.0, 0.0) if ccw else (0.0, 1.0))
    assert (out["action_ccw_pair"] > out["action_cw_pair"]) == (not ccw)
    assert out["moving_steps"] == 400


def test_steps_on_the_ground_or_after_the_end_do_not_count() -> None:
    obs, actions, alive = _circle(1.0)
    alive[200:] = False
    obs[:50, 0, 2] = 0.1  # on the ground
    assert load_tool("flight_handedness").handedness(obs, actions, alive)["moving_steps"] == 150


def test_runs_on_the_shipped_model(capsys) -> None:
    load_tool("flight_handedness").main([str(ROOT / "models" / "l2fc"), "--episodes", "2", "--json"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["moving_steps"] > 0 and 0.0 <= out["circling_ccw"] <= 1.0
    assert not math.isnan(out["action_cw_pair"])
