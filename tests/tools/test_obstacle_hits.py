"""tools/obstacle_hits.py: a hit's geometry on hand-made flights, and a short run on the shipped model."""

from __future__ import annotations

import json

import numpy as np

from .conftest import ROOT, load_tool


def _flights() -> dict[str, np.ndarray]:
    """Two flights from (10, 0) towards the goal at the origin along -x at 2 m/s (0.02 m per step).

    Flight 0 hits obstacle 1, which stands 3 m ahead and 0.5 m across: it ends 0.6 m short of it; it
    spawned in the air facing 100 deg away from the goal. Flight 1 arrives; its nearest obstacle at the
    spawn is 5 m away, it spawned on the ground facing 10 deg away."""
    steps = 400
    x = 10.0 - 0.02 * np.arange(steps)
    pos = np.zeros((2, steps, 3), np.float32)
    pos[:, :, 0], pos[:, :, 2] = x, 1.5
    pos[1, 0, 2] = 0.1  # a ground spawn
    hit_at = int(round((10.0 - (7.0 + np.sqrt(0.6**2 - 0.5**2))) / 0.02))  # 0.6 m from (7, 0.5)
    pos[0, hit_at + 1 :] = np.nan
    obstacles = np.array([[[5.0, 0.0], [7.0, 0.5], [6.0, -1.8]], [[5.0, 0.0], [4.0, 1.0], [3.0, -1.0]]])
    return {
        "positions": pos,
        "obstacles": obstacles.astype(np.float32),
        "lengths": np.array([hit_at + 1, steps]),
        "obstacle_hit": np.array([True, False]),
        "success": np.array([False, True]),
        "yaw_error": np.radians(np.array([[-100.0] * steps, [10.0] * steps], np.float32)),
    }


def test_a_hit_is_placed_against_the_layout_it_started_from():
    figures = load_tool("obstacle_hits").analyse(_flights())
    assert figures["flights"] == 2 and figures["hits"] == 1
    assert figures["hits_by_obstacle"] == [0, 1, 0]
    assert figures["hit_obstacle_along_m_quartiles"][1] == 3.0
    assert figures["hit_obstacle_across_m_quartiles"][1] == 0.5
    assert abs(figures["hit_speed_m_s_quartiles"][1] - 2.0) < 0.01
    assert figures["hit_time_s_quartiles"][1] == 1.34  # 134 steps at 100 Hz
    bins = {tuple(b["clearance_m"]): b for b in figures["by_spawn_clearance"]}
    near = bins[(2.0, 4.0)]  # flight 0: obstacle 1 at 3.04 m - 0.65 m = 2.39 m clearance
    assert near["flights"] == 1 and near["hit_rate"] == 1.0 and near["success_rate"] == 0.0
    far = bins[(4.0, None)]  # flight 1: 5 m - 0.65 m
    assert far["flights"] == 1 and far["success_rate"] == 1.0
    yaw = {tuple(b["yaw_error_deg"]): b for b in figures["by_spawn_yaw_error"]}
    assert yaw[(90.0, 135.0)]["flights"] == 1 and yaw[(90.0, 135.0)]["hit_rate"] == 1.0  # |-100| deg
    assert yaw[(0.0, 45.0)]["flights"] == 1 and yaw[(0.0, 45.0)]["success_rate"] == 1.0
    assert [(r["spawn"], r["flights"], r["hit_rate"]) for r in figures["by_spawn_height"]] == [
        ("ground", 1, 0.0),
        ("air", 1, 1.0),
    ]
    # per slot, against the straight segment from (10, 0) to the goal: obstacle 0 in both flights' way,
    # obstacle 1 in flight 0's (0.5 m across, inside the 0.65 m hit distance) and hit there, 2 in neither
    slots = figures["by_obstacle"]
    assert [r["in_the_way"] for r in slots] == [2, 1, 0]
    assert slots[0]["hit_rate_in_the_way"] == 0.0 and np.isnan(slots[0]["hit_rate_not_in_the_way"])
    assert slots[1]["hit_rate_in_the_way"] == 1.0 and slots[1]["hit_rate_not_in_the_way"] == 0.0
    assert np.isnan(slots[2]["hit_rate_in_the_way"]) and slots[2]["hit_rate_not_in_the_way"] == 0.0


def test_the_bins_count_out_of_bounds_and_time_outs_by_the_spawns_clearance_to_a_wall_and_yaw_error():
    flights = _flights()  # both spawn at (10, 0): on the wall
    flights["positions"][1, 0, :2] = (-3.0, 7.5)  # flight 1 from 2.5 m inside the +y wall
    flights["success"] = np.array([False, False])
    flights["crash_reason"] = np.array([2, 0])  # flight 0 out of bounds, flight 1 neither (a time-out)
    tool = load_tool("obstacle_hits")
    figures = tool.analyse(flights)
    bins = {tuple(b["wall_clearance_m"]): b for b in figures["by_spawn_wall_clearance"]}
    assert bins[(0.0, 1.0)]["flights"] == 1 and bins[(0.0, 1.0)]["out_of_bounds_rate"] == 1.0
    assert bins[(0.0, 1.0)]["timeout_rate"] == 0.0
    assert bins[(2.0, 5.01)]["flights"] == 1 and bins[(2.0, 5.01)]["timeout_rate"] == 1.0
    assert bins[(2.0, 5.01)]["out_of_bounds_rate"] == 0.0 and bins[(1.0, 2.0)]["flights"] == 0
    yaw = {tuple(b["yaw_error_deg"]): b for b in figures["by_spawn_yaw_error"]}
    assert yaw[(90.0, 135.0)]["out_of_bounds_rate"] == 1.0 and yaw[(90.0, 135.0)]["timeout_rate"] == 0.0
    assert yaw[(0.0, 45.0)]["out_of_bounds_rate"] == 0.0 and yaw[(0.0, 45.0)]["timeout_rate"] == 1.0
    walls = tool.analyse(_flights())["by_spawn_wall_clearance"]  # no crash reasons recorded
    assert walls[0]["flights"] == 2 and np.isnan(walls[0]["out_of_bounds_rate"])


def test_the_stacked_shares_split_each_bin_into_its_outcomes():
    flights = _flights()
    flights["crash_reason"] = np.array([0, 0])  # flight 0 hit an obstacle, flight 1 arrived
    tool = load_tool("obstacle_hits")
    shares = tool.stacked_shares(tool.analyse(flights)["by_spawn_yaw_error"])
    # bins 0-45 (flight 1: success), 45-90 (none), 90-135 (flight 0: obstacle), 135-180 (none)
    assert shares.tolist() == [[100.0, 0, 0, 0], [0, 0, 0, 0], [0, 100.0, 0, 0], [0, 0, 0, 0]]
    flights["obstacle_hit"] = np.array([False, False])
    flights["crash_reason"] = np.array([2, 0])  # flight 0 out of bounds instead
    shares = tool.stacked_shares(tool.analyse(flights)["by_spawn_yaw_error"])
    assert shares[2].tolist() == [0, 0, 100.0, 0]


def test_a_short_run_on_the_shipped_model(capsys, tmp_path):
    tool = load_tool("obstacle_hits")
    png = tmp_path / "bins.png"
    args = ["--episodes", "4", "--seed", "3", "--json", "--plot", str(png)]
    assert tool.main([str(ROOT / "models" / "l2fc"), *args]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and list(tmp_path.iterdir()) == [png]
    assert figures["flights"] == 4 and 0.0 <= figures["success_rate"] <= 1.0
    assert sum(b["flights"] for b in figures["by_spawn_clearance"]) == 4


def test_a_named_checkpoint_is_the_one_flown(capsys, tmp_path):
    import pytest

    tool = load_tool("obstacle_hits")
    model = ROOT / "models" / "l2fc"
    args = ["--episodes", "2", "--seed", "5", "--json"]
    tool.main([str(model), *args])
    default = capsys.readouterr().out.strip().splitlines()[-1]
    tool.main([str(model), "--checkpoint", str(model / "policy.pt"), *args])
    assert capsys.readouterr().out.strip().splitlines()[-1] == default
    with pytest.raises(SystemExit):
        tool.main([str(model), "--checkpoint", str(tmp_path / "none.pt"), *args])
    assert "no checkpoint file" in capsys.readouterr().err


def test_a_blinded_slot_seems_to_stand_behind_the_vehicle_and_the_others_are_untouched():
    import pytest
    import torch

    tool = load_tool("obstacle_hits")
    seen = []
    act = tool.blinded(lambda o: seen.append(o) or torch.zeros(len(o), 4), [1])
    obs = torch.arange(2 * 38, dtype=torch.float32).reshape(2, 38)
    obs[0, :2] = torch.tensor([3.0, -4.0])  # 5 m from the goal: "behind" is along (0.6, -0.8)
    act(obs)
    (got,) = seen
    assert got[0, 31:34].tolist() == pytest.approx([4.8, -6.4, 8.0])
    untouched = [i for i in range(38) if not 31 <= i < 34]
    assert torch.equal(got[:, untouched], obs[:, untouched])  # and the caller's observation is unchanged
    assert obs[0, 31] == 31.0
    with pytest.raises(SystemExit):
        tool.main([str(ROOT / "models" / "l2fc"), "--blind", "3"])
