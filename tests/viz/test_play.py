"""``curiofly play``: flights as a GIF (or MP4 through ffmpeg) or a PNG still, and one line + exit 2 for
a user's mistake."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest
from PIL import Image

from curiofly.cli import main as cli
from curiofly.viz import play
from curiofly.viz.flights import FlightScene


def flights() -> dict[str, np.ndarray]:
    """Two synthetic flights: 301 samples to the goal (success), 151 into the ground (crash)."""
    n = 301
    t = np.linspace(0, 1, n)[:, None]
    pos = np.full((2, n, 3), np.nan)
    pos[0] = (1 - t) * [-6.0, 7.0, 0.1] + t * [0.0, 0.0, 1.5]
    pos[1, :151] = (1 - t[:151]) * [5.0, -6.0, 2.0] + t[:151] * [4.0, -5.0, 0.1]
    yaw = np.where(np.isfinite(pos[..., 0]), np.linspace(0, 3, n)[None], np.nan)
    return {
        "positions": pos, "yaw": yaw, "lengths": np.array([301, 151]), "goal": np.array([0.0, 0.0, 1.5]),
        "obstacles": np.array([[[-3, 3.5], [-4, 5], [1, 2]], [[3, -3], [4.5, -2], [2, -4]]], dtype=float),
        "success": np.array([True, False]), "crashed": np.array([False, True]),
        "obstacle_hit": np.array([False, False]), "crash_reason": np.array([0, 2]),
    }  # fmt: skip


def red_pixels(image: Image.Image) -> int:
    """Pixels close to matplotlib's tab:red (flight 1's path and obstacles)."""
    rgb = np.asarray(image.convert("RGB"), dtype=np.int64)
    return int((np.abs(rgb - [214, 39, 40]).sum(-1) < 60).sum())


def test_frame_indices_are_subsampled_with_both_ends_and_a_pause() -> None:
    idx = play.frame_indices(3001, 120, hold=15)
    assert len(idx) == 135 and idx[0] == 0 and (idx[119:] == 3000).all()
    assert (np.diff(idx[:120]) > 0).all()


def test_a_gif_animates_the_flights_within_the_frame_budget(tmp_path) -> None:
    scene = FlightScene(label="synthetic")
    out = play.render_flights(flights(), tmp_path / "f.gif", scene, fps=10, max_frames=12, dpi=40)
    gif = Image.open(out)
    assert 2 <= gif.n_frames <= 13 and gif.info["duration"] == 100 and gif.info["loop"] == 0
    gif.seek(0)
    first = gif.convert("RGB")
    gif.seek(gif.n_frames - 1)
    last = gif.convert("RGB")
    assert first.size == (400, 304)  # 10 x 7.6 in at 40 dpi
    # the moving artists are drawn on the static scene: flight 1's red path grows from nothing
    assert red_pixels(last) > red_pixels(first) + 30
    assert out.stat().st_size < 1_000_000 and not list(tmp_path.glob("*.tmp*"))


def test_a_png_is_the_whole_flights(tmp_path) -> None:
    out = play.render_flights(flights(), tmp_path / "f.png")
    still = Image.open(out)
    assert still.size == (1200, 912) and red_pixels(still) > 1000


def test_mp4_without_ffmpeg_says_to_write_a_gif(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(play.shutil, "which", lambda name: None)
    with pytest.raises(ValueError, match=r"ffmpeg.*--out .*f\.gif"):
        play.render_flights(flights(), tmp_path / "f.mp4")


def test_mp4_frames_are_piped_to_ffmpeg_whole(tmp_path, monkeypatch) -> None:
    fake = tmp_path / "bin" / "ffmpeg"  # stands in for ffmpeg: copies the raw frames to the output path
    fake.parent.mkdir()
    fake.write_text('#!/bin/sh\nfor last; do :; done\ncat > "$last"\n')
    fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("PATH", f"{fake.parent}{os.pathsep}{os.environ['PATH']}")
    out = play.render_flights(flights(), tmp_path / "f.mp4", fps=5, max_frames=4, dpi=40)
    frames = 4 + 5  # and a one-second pause on the last
    assert out.stat().st_size == frames * 400 * 304 * 4


def test_play_renders_a_run_folder(tiny_l2fc_run, tmp_path, capsys) -> None:
    out = tmp_path / "flight.gif"
    assert cli(["play", str(tiny_l2fc_run), "--episodes", "1", "--out", str(out), "--max-frames", "4"]) == 0
    said = capsys.readouterr().out
    assert "flight 1:" in said and f"written: {out}" in said and Image.open(out).n_frames >= 2


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["{tmp}/nothing", "--out", "{tmp}/f.gif"], "is not a run folder"),
        (["{run}", "--out", "{tmp}/f.jpg"], "--out must end in .gif, .mp4, .png"),
        (["{run}", "--out", "{tmp}/file.txt/f.gif"], "cannot create the folder"),
        (["{run}", "--episodes", "0"], "--episodes must be >= 1"),
        (["{run}", "--seed", "x"], "invalid int value"),
    ],
)
def test_user_mistakes_exit_2_with_one_line(args, says, tiny_l2fc_run, tmp_path, capsys) -> None:
    (tmp_path / "file.txt").write_text("a file where a folder would go")
    argv = [a.format(tmp=tmp_path, run=tiny_l2fc_run) for a in args]
    assert cli(["play", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("curiofly play: error:") and "\n" not in err and says in err, err
