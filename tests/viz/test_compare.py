"""`curiofly plot compare`: seed bands, smoothing, the final-window summary and bad input."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from curiofly.viz.compare import final_window_means, load_run, main, plot_comparison, smooth

KEYS = ["iteration", "env_steps", "wall_s", "episode/return", "episode/failed_fly", "episode/success",
        "reward/int"]  # fmt: skip


def write_run(folder, algo: str, seed: int, returns: list[float], r_int: list[float] | None = None):
    folder.mkdir(parents=True)
    kind, _, curiosity = algo.partition("-")
    section = {"kind": kind, "curiosity": {"kind": curiosity} if curiosity else None}
    (folder / "config.json").write_text(json.dumps({"version": 2, "algo": section, "seed": seed}))
    with (folder / "metrics.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, KEYS)
        writer.writeheader()
        for i, ret in enumerate(returns):
            writer.writerow({
                "iteration": i + 1, "env_steps": 100 * (i + 1), "wall_s": i, "episode/return": ret,
                "episode/failed_fly": 0.5, "episode/success": "" if i == 0 else 0.25,
                "reward/int": "" if r_int is None else r_int[i],
            })  # fmt: skip
    return folder


def test_smooth_is_a_trailing_mean_that_skips_nans() -> None:
    values = np.array([1.0, math.nan, 3.0, 5.0])
    np.testing.assert_allclose(smooth(values, 2), [1.0, 1.0, 3.0, 4.0])
    np.testing.assert_allclose(smooth(values, 1), values)
    assert math.isnan(smooth(np.array([math.nan, 1.0]), 1)[0])


def test_final_window_means_average_the_last_tenth(tmp_path) -> None:
    run = load_run(write_run(tmp_path / "a", "ppo", 0, [float(i) for i in range(20)]))
    means = final_window_means(run)
    assert means["episode/return"] == pytest.approx(18.5)  # the last 2 of 20 iterations
    assert means["episode/success"] == pytest.approx(0.25)
    assert math.isnan(means["reward/int"]) and means["env_steps"] == 2000


def test_plot_groups_seeds_and_writes_figure_and_summary(tmp_path) -> None:
    """The summary's grouping is checked; the figure only as a smoke test (a non-trivial PNG exists)."""
    runs = [
        write_run(tmp_path / "ppo0", "ppo", 0, [1.0] * 10),
        write_run(tmp_path / "ppo1", "ppo", 1, [3.0] * 12),  # longer: cut to the shorter seed in the band
        write_run(tmp_path / "hcm0", "ppo-hcm", 0, [2.0] * 10, r_int=[0.1] * 10),
    ]
    path, summary = plot_comparison(runs, tmp_path / "fig" / "cmp.png", window=3)
    assert path.stat().st_size > 1000 and path.with_suffix(".json").exists()
    assert set(summary) == {"ppo", "ppo-hcm"} and len(summary["ppo"]) == 2
    assert summary["ppo-hcm"][str(tmp_path / "hcm0")]["reward/int"] == pytest.approx(0.1)
    assert not list(tmp_path.glob("fig/*.tmp*"))


def test_cli_rejects_a_folder_that_is_not_a_run(tmp_path, capsys) -> None:
    assert main([str(tmp_path), "--out", str(tmp_path / "x.png")]) == 2
    assert "no config.json" in capsys.readouterr().err


def _png_width(path) -> int:
    return int.from_bytes(path.read_bytes()[16:20], "big")  # the IHDR chunk's width


def test_a_panel_without_data_is_left_out(tmp_path) -> None:
    """Without curiosity no run has an intrinsic reward: three panels (5 in. each at 80 dpi), not four."""
    ppo = [write_run(tmp_path / f"ppo{s}", "ppo", s, [1.0] * 10) for s in (0, 1)]
    path, _ = plot_comparison(ppo, tmp_path / "ppo.png")
    assert _png_width(path) == 3 * 5 * 80
    hcm = write_run(tmp_path / "hcm0", "ppo-hcm", 0, [2.0] * 10, r_int=[0.1] * 10)
    path, _ = plot_comparison([*ppo, hcm], tmp_path / "both.png")
    assert _png_width(path) == 4 * 5 * 80


def test_runs_that_never_ended_an_episode_give_a_clear_error(tmp_path) -> None:
    run = tmp_path / "young"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"version": 2, "algo": {"kind": "ppo", "curiosity": None}}))
    (run / "metrics.csv").write_text("iteration,env_steps,episode/return\n1,100,\n2,200,\n")
    with pytest.raises(ValueError, match="no run has ended an episode yet"):
        plot_comparison([run], tmp_path / "none.png")
