"""`curiofly plot flights`: the figure from a trajectories dict, the outcome texts, a real run folder
through the CLI, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from curiofly.viz.flights import FlightScene, collect_flights, draw_flights, main, outcome_text


def synthetic_flights() -> dict[str, np.ndarray]:
    """Four flights with the keys of ``EvalResult.trajectories``: a success, a ground crash, an obstacle
    hit and a timeout; NaN after each flight's end, as the evaluation pads them."""
    length = 301
    t = np.linspace(0.0, 1.0, length)[:, None]
    goal = np.array([0.0, 0.0, 1.5])
    spawns = np.array([[-6.0, 7.0, 0.1], [8.0, -6.0, 2.0], [-7.0, -8.0, 1.0], [6.0, 9.0, 0.1]])
    pos = np.stack([(1 - t) * s + t * goal for s in spawns])  # (k, L, 3)
    lengths = np.array([301, 21, 150, 301])
    steps = np.arange(length)[None]
    pos = np.where((steps < lengths[:, None])[..., None], pos, np.nan)
    yaw = np.where(steps < lengths[:, None], np.arctan2(-pos[..., 1], -pos[..., 0]), np.nan)
    obstacles = 0.5 * spawns[:, None, :2] + np.array([[0.0, 0.0], [1.0, -1.0], [-1.5, 0.5]])  # (k, 3, 2)
    obstacles[3, 2] = np.nan  # an absent obstacle is skipped
    return {
        "positions": pos.astype(np.float32),
        "yaw": yaw.astype(np.float32),
        "obstacles": obstacles.astype(np.float32),
        "lengths": lengths,
        "goal": goal.astype(np.float32),
        "success": np.array([True, False, False, False]),
        "crashed": np.array([False, True, True, False]),
        "obstacle_hit": np.array([False, False, True, False]),
        "crash_reason": np.array([0, 4, 5, 0]),
    }


def test_draw_writes_png_and_pdf_side_by_side_and_no_temporary_file(tmp_path) -> None:
    png, pdf = draw_flights(synthetic_flights(), tmp_path / "fig" / "flights.png", FlightScene(label="t"))
    assert (png, pdf) == (tmp_path / "fig" / "flights.png", tmp_path / "fig" / "flights.pdf")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert pdf.read_bytes()[:5] == b"%PDF-" and pdf.stat().st_size > 5_000
    assert sorted(p.name for p in (tmp_path / "fig").iterdir()) == ["flights.pdf", "flights.png"]


def test_draw_accepts_a_pdf_path_and_one_flight_without_crash_reasons(tmp_path) -> None:
    traj = {key: value[:1] for key, value in synthetic_flights().items() if key != "crash_reason"}
    png, pdf = draw_flights({**traj, "goal": np.array([0.0, 0.0, 1.5])}, tmp_path / "one.pdf")
    assert png.stat().st_size > 0 and pdf.stat().st_size > 0


def test_draw_rejects_another_suffix(tmp_path) -> None:
    with pytest.raises(ValueError, match=".png or .pdf"):
        draw_flights(synthetic_flights(), tmp_path / "flights.svg")


def test_outcome_texts_name_the_end_and_its_time() -> None:
    traj, scene = synthetic_flights(), FlightScene(dt=0.01)
    success = outcome_text(traj, 0, scene)
    assert success.startswith("success at 3.0 s (in goal region from ") and success.endswith(" s)")
    assert outcome_text(traj, 1, scene) == "crash (ground) at 0.2 s"
    assert outcome_text(traj, 2, scene) == "obstacle hit at 1.5 s"
    assert outcome_text(traj, 3, scene) == "timeout at 3.0 s, 0.0 m from the goal"
    del traj["crash_reason"]
    assert outcome_text(traj, 1, scene) == "crash at 0.2 s"


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A real L2FC run folder: one PPO iteration of 4 x 32 steps, episodes cut at 200 steps."""
    from curiofly.cli import main as cli

    out = tmp_path_factory.mktemp("runs")
    args = "train --algo ppo --task l2fc --total-steps 128 --num-envs 4 --steps-per-env 32 --ppo.epochs 1"
    args += " --env-compile off --l2fc.time-limit 200 --output.eval-episodes 0 --output.no-progress"
    args += " --output.no-tensorboard --name tiny --out"
    assert cli(args.split() + [str(out)]) == 0
    return out / "tiny"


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
