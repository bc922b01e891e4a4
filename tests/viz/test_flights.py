"""`curiofly.viz.flights`: the figure from a trajectories dict and the outcome texts (the real run
folder through the CLI is in tests/train/test_flights.py)."""

from __future__ import annotations

import numpy as np
import pytest

from curiofly.viz.flights import FlightScene, draw_flights, outcome_text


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
