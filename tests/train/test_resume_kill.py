"""kill -9 at any point of a run, then ``--resume``: the resumed run's metrics equal the uninterrupted
run's (CPU, same seed), for PPO, PPO+HCM and SAC.

Each case kills a real ``curiofly train`` subprocess (`tests.train.kill_driver`) at one point or
several in a row (each resume killed again), resumes it to the end and compares every metric but wall
times with a twin that ran uninterrupted. Small on purpose: Hover, 2 copies, tiny rollouts, a
checkpoint every iteration.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from curiofly.train.checkpoint import checkpoint_paths
from curiofly.train.cli import parse_config
from curiofly.train.logger import read_metrics
from curiofly.train.runner import train

ROOT = Path(__file__).resolve().parents[2]
ITERATIONS = 4
COMMON = (
    "--task hover --num-envs 2 --env-compile off --output.checkpoint-every 1 --output.eval-episodes 0 "
    "--output.no-progress --output.no-tensorboard --threads 1"
)
ALGOS = {
    "ppo": "--steps-per-env 16 --ppo.epochs 2 --ppo.minibatch-size 16",
    "ppo-hcm": "--steps-per-env 16 --ppo.epochs 2 --ppo.minibatch-size 16 --hcm.segment-length 4 "
    "--hcm.train-every 2 --hcm.train-steps 2 --hcm.batch-size 8 --hcm.ensemble-size 2 --hcm.hidden 8",
    "sac": "--window-steps 32 --sac.learning-starts 48 --sac.batch-size 16 --sac.buffer-size 1000",
}
STEPS_PER_ITERATION = 32  # 2 copies x 16 steps (PPO), SAC's window


def _argv(algo: str, out: Path, name: str) -> list[str]:
    total = ["--total-steps", str(STEPS_PER_ITERATION * ITERATIONS)]
    return ["--algo", algo, *COMMON.split(), *ALGOS[algo].split(), *total, "--out", str(out), "--name", name]


def _killed(argv: list[str], point: str, iteration: int) -> None:
    """Run ``curiofly train argv`` in a subprocess that SIGKILLs itself at ``point`` of ``iteration``."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "tests.train.kill_driver", point, str(iteration), *argv]
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == -signal.SIGKILL, f"not killed ({done.returncode}): {done.stderr[-2000:]}"


def _timing(key: str) -> bool:
    """Metrics that measure wall time (they differ between any two runs)."""
    return key == "wall_s" or key.startswith(("time/", "perf/")) or "time_" in key or key.endswith("train_s")


def _same(a: object, b: object) -> bool:
    both_nan = isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)
    return a == b or both_nan


def assert_same_metrics(run: Path, twin: Path) -> None:
    rows, twin_rows = read_metrics(run), read_metrics(twin)
    assert [r["iteration"] for r in rows] == list(range(1, ITERATIONS + 1))
    assert len(rows) == len(twin_rows)
    diffs = [
        f"iteration {r['iteration']}: {k} {r[k]!r} != {t.get(k)!r}"
        for r, t in zip(rows, twin_rows, strict=True)
        for k in sorted(set(r) | set(t))
        if not _timing(k) and not _same(r.get(k), t.get(k))
    ]
    assert not diffs, "\n".join(diffs[:20])


@pytest.fixture(autouse=True)
def _no_overview_figure(monkeypatch) -> None:
    """The end-of-run figure costs seconds and compares nothing (tests/viz draws it)."""
    import curiofly.viz.run_figure as run_figure

    monkeypatch.setattr(run_figure, "plot_run_overview", lambda run_dir: None)


def run_case(tmp_path: Path, algo: str, kills: list[tuple[str, int]]) -> Path:
    """The uninterrupted twin, then a run killed at each of ``kills`` in turn and resumed to the end."""
    twin = train(parse_config(_argv(algo, tmp_path, "twin")), echo=False).run_dir
    run = tmp_path / "killed"
    for i, (point, iteration) in enumerate(kills):
        argv = _argv(algo, tmp_path, "killed") if i == 0 else ["--resume", str(run)]
        _killed(argv, point, iteration)
    train(parse_config(["--resume", str(run)]), echo=False)
    assert_same_metrics(run, twin)
    return run


def test_ppo_killed_while_writing_a_checkpoint_then_a_metrics_row(tmp_path) -> None:
    run = run_case(tmp_path, "ppo", [("checkpoint", 2), ("metrics", 3)])
    assert not list((run / "checkpoints").glob(".*.tmp"))  # the half-written checkpoint was cleaned up
    assert len(checkpoint_paths(run)) == 3  # keep_checkpoints


def test_ppo_hcm_killed_in_a_rollout(tmp_path) -> None:
    """HCM trains in a background thread ('overlap'): its state is joined into every checkpoint."""
    run_case(tmp_path, "ppo-hcm", [("rollout", 3)])


def test_sac_killed_between_its_log_row_and_its_checkpoint(tmp_path) -> None:
    run_case(tmp_path, "sac", [("between", 2)])


@pytest.mark.slow
@pytest.mark.parametrize("algo", list(ALGOS))
@pytest.mark.parametrize("point", ["rollout", "checkpoint", "metrics", "between"])
def test_every_kill_point_of_every_algorithm(tmp_path, algo: str, point: str) -> None:
    run_case(tmp_path, algo, [(point, 1), (point, 3)])
