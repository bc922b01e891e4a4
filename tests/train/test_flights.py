"""`curiofly plot flights` on a real run folder through the CLI, and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from curiofly.train.flights import collect_flights, main


@pytest.fixture(scope="module")
def tiny_run(tiny_l2fc_run, tmp_path_factory):
    """A copy of the shared tiny run folder (these tests write its figures/)."""
    import shutil

    return Path(shutil.copytree(tiny_l2fc_run, tmp_path_factory.mktemp("flights") / "tiny"))


def test_cli_draws_a_real_run_into_its_figures_folder(tiny_run, capsys) -> None:
    from curiofly.cli import main as cli

    assert cli(["plot", "flights", str(tiny_run), "--episodes", "2", "--seed", "3"]) == 0
    printed = capsys.readouterr().out
    assert "flight 1: " in printed and "flight 2: " in printed
    figures = tiny_run / "figures"
    assert (figures / "flights.png").stat().st_size > 10_000 and (figures / "flights.pdf").stat().st_size > 0


def test_collected_flights_carry_positions_yaw_obstacles_and_how_they_ended(tiny_run) -> None:
    traj, scene = collect_flights(tiny_run, episodes=3, seed=3)
    assert traj["positions"].shape[0] == 3 and traj["positions"].shape[2] == 3
    assert traj["yaw"].shape == traj["positions"].shape[:2] and traj["obstacles"].shape == (3, 3, 2)
    assert traj["lengths"].max() <= 201 and traj["crash_reason"].dtype == np.int64
    assert ((traj["crash_reason"] > 0) == traj["crashed"]).all()  # a code exactly where it crashed
    assert scene.dt == pytest.approx(0.01) and scene.obstacle_radius == pytest.approx(0.25)
    assert "tiny: ppo on l2fc, iteration 1" in scene.label


def test_a_folder_that_is_not_a_run_exits_2_with_one_line(tmp_path, capsys) -> None:
    assert main([str(tmp_path / "no-such-run")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not a run folder" in err


def test_a_run_folder_without_checkpoints_exits_2(tmp_path, capsys) -> None:
    (tmp_path / "config.json").write_text("{}")
    assert main([str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("curiofly plot flights: error:")
