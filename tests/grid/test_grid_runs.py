"""The smoke grid end to end: on a local Ray instance, rerun (trains nothing), killed with SIGKILL and
rerun (finishes, resuming what had checkpoints), stopped with SIGTERM (no worker outlives it), and
`curiofly report` on it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from curiofly.cli import main as cli
from curiofly.grid.cell import cell_status
from curiofly.grid.run import run_grid
from curiofly.grid.spec import load_spec
from curiofly.train.checkpoint import checkpoint_paths
from curiofly.train.logger import read_metrics

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ROOT / "experiments" / "smoke.toml"


def _learning(run: Path) -> tuple[list[dict], dict]:
    """A run's metrics rows and final evaluation without the timings (which differ between runs)."""

    def timing(key: str) -> bool:
        return key.startswith(("time/", "perf/")) or "time" in key or key.endswith("_s")

    rows = [{k: v for k, v in r.items() if not timing(k)} for r in read_metrics(run)]
    (final,) = sorted((run / "eval").glob("eval_*.json"))
    evaluation = {k: v for k, v in json.loads(final.read_text()).items() if not timing(k)}
    return rows, evaluation


@pytest.fixture(scope="module")
def ray_grid(tmp_path_factory: pytest.TempPathFactory) -> Path:
    ray = pytest.importorskip("ray")
    out = tmp_path_factory.mktemp("grid") / "smoke-ray"
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        result = run_grid(load_spec(SMOKE), out, backend="ray", progress=False)
    finally:
        ray.shutdown()
    assert {k: o.action for k, o in result.outcomes.items()} == dict.fromkeys(
        ["ppo/s0", "ppo/s1", "ppo-hcm/s0", "ppo-hcm/s1"], "trained"
    ), result.outcomes
    return out


def test_ray_backend_finishes_every_cell(ray_grid: Path) -> None:
    for cell in load_spec(SMOKE).cells(ray_grid):
        assert cell_status(cell).state == "finished"
        assert (ray_grid / "logs" / f"{cell.arm.name}-s{cell.seed}.log").exists()
    assert json.loads((ray_grid / "grid.json").read_text())["name"] == "smoke"


def test_rerun_trains_nothing(ray_grid: Path, capsys: pytest.CaptureFixture[str]) -> None:
    files = {p: p.stat().st_mtime_ns for p in ray_grid.glob("*/s*/**/*") if p.is_file()}
    events = (ray_grid / "grid.jsonl").read_text()
    assert cli(["grid", str(SMOKE), "--out", str(ray_grid), "--no-progress"]) == 0
    assert {p: p.stat().st_mtime_ns for p in ray_grid.glob("*/s*/**/*") if p.is_file()} == files
    assert (ray_grid / "grid.jsonl").read_text() == events  # no cell ran
    assert capsys.readouterr().out.count("finished") == 4


def _grid_process(out: Path) -> subprocess.Popen:
    """`curiofly grid` of the smoke spec into ``out`` as a real subprocess, 2 workers, its own session."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, "-m", "curiofly.cli", "grid", str(SMOKE), "--out", str(out), "--workers", "2"]
    return subprocess.Popen(cmd + ["--no-progress"], cwd=ROOT, env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip


def _wait_for_checkpoints(proc: subprocess.Popen, cells: list, count: int) -> None:
    """Until some cell has ``count`` checkpoints, while the grid still runs (at most 300 s)."""
    deadline = time.monotonic() + 300
    while max(len(checkpoint_paths(c.run_dir)) for c in cells) < count:
        assert proc.poll() is None, "the grid ended before it could be stopped"
        assert time.monotonic() < deadline, f"no cell with {count} checkpoint(s) within 300 s"
        time.sleep(0.1)


@pytest.fixture(scope="module")
def killed_grid(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, int], dict]:
    """The smoke grid in a real subprocess, SIGKILLed (with its workers) once a cell has 2 checkpoints,
    then rerun here. Returns (grid, checkpoints per cell at the kill, the rerun's outcomes)."""
    out = tmp_path_factory.mktemp("grid") / "smoke-killed"
    cells = load_spec(SMOKE).cells(out)
    proc = _grid_process(out)
    try:
        _wait_for_checkpoints(proc, cells, 2)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the grid and its workers: a machine that went away
        except ProcessLookupError:  # it ended on its own meanwhile: the resume assertions below say so
            pass
        proc.wait()
    at_kill = {c.key: len(checkpoint_paths(c.run_dir)) for c in cells}
    result = run_grid(load_spec(SMOKE), out, backend="local", workers=2, progress=False)
    return out, at_kill, result.outcomes


def _children(pid: int) -> set[int]:
    """Pids of the live processes whose parent is ``pid`` (Linux /proc)."""
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # ended while we looked
            continue
        if int(fields[1]) == pid:
            out.add(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_sigterm_to_the_grid_stops_its_workers_with_a_checkpoint(tmp_path: Path) -> None:
    out = tmp_path / "smoke-terminated"
    cells = load_spec(SMOKE).cells(out)
    proc = _grid_process(out)
    try:
        _wait_for_checkpoints(proc, cells, 1)
        workers = _children(proc.pid)
        assert workers, "no worker process found"
        proc.send_signal(signal.SIGTERM)  # the grid's process alone, as `kill PID` does
        assert proc.wait(timeout=180) == 130
        deadline = time.monotonic() + 30
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [w for w in workers if _alive(w)], "a worker outlived the grid"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()


def test_killed_grid_resumes_and_finishes(killed_grid: tuple[Path, dict[str, int], dict]) -> None:
    out, at_kill, outcomes = killed_grid
    assert all(o.action in ("trained", "resumed", "skipped") for o in outcomes.values()), outcomes
    for cell in load_spec(SMOKE).cells(out):
        assert cell_status(cell).state == "finished"
        if at_kill[cell.key]:  # it had a checkpoint: continued from it, never trained again from scratch
            assert outcomes[cell.key].action == "resumed", outcomes[cell.key]
    assert any(o.action == "resumed" for o in outcomes.values())


def test_cells_not_interrupted_match_the_uninterrupted_grid(
    killed_grid: tuple[Path, dict[str, int], dict], ray_grid: Path
) -> None:
    out, at_kill, _ = killed_grid
    fresh = [key for key, n in at_kill.items() if n == 0]
    assert fresh, "every cell had started at the kill"
    for key in fresh:  # local processes and Ray tasks, same seeds: the same numbers
        assert _learning(out / key) == _learning(ray_grid / key)


def test_resumed_cells_match_the_uninterrupted_grid(
    killed_grid: tuple[Path, dict[str, int], dict], ray_grid: Path
) -> None:
    out, at_kill, _ = killed_grid
    for key in (k for k, n in at_kill.items() if n):
        assert _learning(out / key) == _learning(ray_grid / key)


def test_report_on_the_smoke_grid(ray_grid: Path, tmp_path: Path) -> None:
    assert cli(["report", str(ray_grid), "--out", str(tmp_path), "--reps", "300"]) == 0
    for stem in ("fig1_reward_failed", "fig2_errors", "fig3_distances", "fig4_visitation", "fig5_flights",
                 "stats_iqm", "stats_probability_of_improvement", "stats_performance_profiles",
                 "stats_sample_efficiency"):  # fmt: skip
        for suffix in (".png", ".pdf"):
            assert (tmp_path / f"{stem}{suffix}").stat().st_size > 1000, stem + suffix
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert set(stats["arms"]) == {"ppo", "ppo-hcm"}
    for arm in stats["arms"].values():
        assert arm["runs"] == 2 and arm["seeds"] == [0, 1]
        for score in ("success", "return"):
            iqm = arm[score]["iqm"]
            assert iqm["ci_low"] <= iqm["value"] <= iqm["ci_high"]
    returns = [r["return"] for r in stats["runs"] if r["arm"] == "ppo"]
    assert stats["arms"]["ppo"]["return"]["iqm"]["value"] == pytest.approx(
        sum(returns) / 2
    )  # IQM of 2 = mean
    poi = stats["probability_of_improvement"]
    assert poi["target"] == "ppo-hcm" and set(poi["versus"]) == {"ppo"}
    for score in ("success", "return"):
        p = poi["versus"]["ppo"][score]
        assert 0.0 <= p["ci_low"] <= p["value"] <= p["ci_high"] <= 1.0
    report = (tmp_path / "report.md").read_text()
    assert "fig5_flights.png" in report and report.count("| ppo") >= 3  # IQM table, runs table


def test_a_grid_kept_without_its_checkpoints_is_still_finished_and_reports_alike(
    ray_grid: Path, tmp_path: Path
) -> None:
    """Deleting every finished cell's checkpoints/ (a grid's results carried to another machine without
    their training state): a rerun trains nothing, and the report's statistics are the same."""
    import shutil

    kept = tmp_path / "kept"
    shutil.copytree(ray_grid, kept)
    for folder in kept.glob("*/s*/checkpoints"):
        shutil.rmtree(folder)
    assert not list(kept.glob("*/s*/checkpoints"))
    for cell in load_spec(SMOKE).cells(kept):
        status = cell_status(cell)
        assert status.state == "finished" and "checkpoints removed" in status.detail, status
    events = (kept / "grid.jsonl").read_text()
    assert cli(["grid", str(SMOKE), "--out", str(kept), "--no-progress"]) == 0
    assert (kept / "grid.jsonl").read_text() == events  # no cell ran
    assert not list(kept.glob("*/s*/checkpoints"))
    for grid, out in ((ray_grid, tmp_path / "full"), (kept, tmp_path / "results-only")):
        assert cli(["report", str(grid), "--out", str(out), "--reps", "300"]) == 0
    full, results_only = (
        json.loads((tmp_path / d / "stats.json").read_text()) for d in ("full", "results-only")
    )
    assert results_only["arms"] == full["arms"]
    assert results_only["probability_of_improvement"] == full["probability_of_improvement"]
