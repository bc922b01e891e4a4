"""tools/spawn_outcomes.py: per-spawn outcomes of several policies on hand-made flights, and a short run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from curiofly.envs.termination import CRASH_NONE, CRASH_OBSTACLE, CRASH_OUT_OF_BOUNDS

from .conftest import ROOT, load_tool


def _flights(success: list[int], crash: list[int]) -> dict[str, np.ndarray]:
    """Four spawns along x, each facing 10 deg more away from the goal; the policy's outcomes given."""
    spawn = np.array([[2.0 * k, 1.0, 0.1] for k in range(4)], np.float32)
    return {
        "success": np.array(success, bool),
        "crash_reason": np.array(crash),
        "spawn": spawn,
        "yaw_error": np.radians(np.array([10.0, 20.0, 30.0, 40.0], np.float32)),
        "obstacles": np.zeros((4, 3, 2), np.float32),
    }


def test_the_spawns_are_counted_by_how_many_policies_solve_them():
    o, b, n = CRASH_OBSTACLE, CRASH_OUT_OF_BOUNDS, CRASH_NONE
    flights = [
        _flights([1, 1, 0, 0], [n, n, o, o]),
        _flights([1, 0, 1, 0], [n, o, n, b]),
        _flights([1, 1, 0, 0], [n, n, b, n]),
    ]
    figures = load_tool("spawn_outcomes").compare(["a", "b", "c"], flights)
    assert figures["success_rate"] == [0.5, 0.5, 0.5]
    assert figures["solved_by_any"] == 0.75 and figures["solved_by_all"] == 0.25  # spawns 0-2; spawn 0
    assert figures["spawns_by_policies_solving"] == [1, 1, 1, 1]  # spawns 3, 2, 1, 0 by 0, 1, 2, 3
    # failures a = c = (0, 0, 1, 1), b = (0, 1, 0, 1): corr(a, c) = 1, corr(a, b) = corr(b, c) = 0
    assert figures["failure_correlation_mean"] == pytest.approx(1.0 / 3.0)
    (row,) = figures["unsolved"]
    assert row["spawn"] == 3 and row["position_m"] == [6.0, 1.0, 0.1] and row["yaw_error_deg"] == 40.0
    assert row["crash_reasons"] == ["obstacle", "out_of_bounds", "time-out"]


def test_policies_that_started_elsewhere_are_not_compared():
    other = _flights([1, 1, 1, 1], [0] * 4)
    other["spawn"] = other["spawn"] + 0.5
    with pytest.raises(ValueError, match="did not start from the spawns of a"):
        load_tool("spawn_outcomes").compare(["a", "b"], [_flights([1, 1, 1, 1], [0] * 4), other])


def test_a_short_run_on_the_shipped_model_against_itself(capsys):
    tool = load_tool("spawn_outcomes")
    model = ROOT / "models" / "l2fc"
    args = [str(model), f"{model}@{model / 'policy.pt'}", "--episodes", "3", "--seed", "7", "--json"]
    assert tool.main(args) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert figures["spawns"] == 3 and figures["success_rate"][0] == figures["success_rate"][1]
    assert figures["solved_by_any"] == figures["solved_by_all"] == figures["success_rate"][0]
    with pytest.raises(SystemExit):
        tool.main([str(model), "--episodes", "3"])
    assert "at least two policies" in capsys.readouterr().err


def test_noise_draws_split_the_spawns_into_always_never_and_sometimes():
    solved = np.array([[1, 1, 0, 0, 1], [1, 0, 0, 0, 1], [1, 1, 0, 1, 1]], bool)  # 3 draws x 5 spawns
    figures = load_tool("spawn_outcomes").noise_figures(solved)
    assert figures["success_rate"] == pytest.approx(9 / 15)
    assert figures["solved_always"] == 0.4 and figures["solved_never"] == 0.2  # spawns 0, 4; spawn 2
    assert figures["solved_sometimes"] == 0.4  # spawns 1, 3


def test_noise_draws_of_one_policy_keep_its_spawns(capsys):
    tool = load_tool("spawn_outcomes")
    model = ROOT / "models" / "l2fc"
    draws = tool.noise_draws(str(model), 1, 14, 2)  # seed 14: the flight crashes at step ~70
    assert draws.shape == (2, 1) and draws.dtype == bool
    own = tool.fly(str(model), 1, 14)["success"]
    assert np.array_equal(draws[0], own)  # draw 0 is the seed's own noise: the evaluation's flights
    with pytest.raises(SystemExit):
        tool.main([str(model), "--noise-draws", "0"])
    assert "--noise-draws must be >= 1, got 0" in capsys.readouterr().err


def test_the_command_reports_each_policys_noise_shares(capsys, monkeypatch):
    tool = load_tool("spawn_outcomes")
    solved = np.array([[1, 0, 0, 1], [1, 1, 0, 1]], bool)
    monkeypatch.setattr(tool, "noise_draws", lambda spec, episodes, seed, draws: solved)
    assert tool.main(["runs/a", "--episodes", "4", "--noise-draws", "2", "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert "at every draw 50.0%, at none 25.0%, at some 25.0%" in lines[0]
    assert json.loads(lines[-1])["noise"]["runs/a"] == tool.noise_figures(solved)
