"""One run loop for every algorithm: PPO and SAC write the same run-folder layout through
`curiofly.train.runner.train`, and both stop cleanly on SIGTERM with a checkpoint to resume from."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from curiofly.train.checkpoint import latest_checkpoint, load_checkpoint
from curiofly.train.cli import main as train_cli
from curiofly.train.logger import read_metrics

ROOT = Path(__file__).resolve().parents[2]
COMMON = [
    "--task", "hover", "--num-envs", "4", "--env-compile", "off", "--threads", "1",
    "--output.checkpoint-every", "1", "--output.visitation-every", "1", "--output.no-progress",
]  # fmt: skip
ALGO_FLAGS = {
    "ppo": ["--algo", "ppo", "--steps-per-env", "16", "--ppo.epochs", "1", "--net.hidden", "16"],
    "sac": [
        "--algo", "sac", "--window-steps", "64", "--sac.batch-size", "16", "--sac.net-arch", "16", "16",
        "--sac.buffer-size", "5000", "--sac.learning-starts", "32",
    ],
}  # fmt: skip


def layout(run: Path) -> set[str]:
    """The run folder's files, iteration numbers replaced by N (TensorBoard's event files by tb/*)."""
    names = {re.sub(r"\d{7}", "N", str(p.relative_to(run))) for p in run.rglob("*") if p.is_file()}
    return {"tb/*" if name.startswith("tb/") else name for name in names}


def test_ppo_and_sac_write_the_same_run_folder(tmp_path) -> None:
    for algo, flags in ALGO_FLAGS.items():
        argv = [*COMMON, *flags, "--total-steps", "128", "--output.eval-episodes", "2"]
        assert train_cli([*argv, "--out", str(tmp_path), "--name", algo]) == 0
    ppo, sac = layout(tmp_path / "ppo"), layout(tmp_path / "sac")
    assert ppo == sac
    assert {"config.json", "metrics.csv", "metrics.jsonl", "summary.txt", "checkpoints/ckpt_N.pt",
            "visitation/visit_N.npz", "eval/eval_N.json"} <= ppo  # fmt: skip
    for algo in ALGO_FLAGS:
        saved = json.loads((tmp_path / algo / "config.json").read_text())
        assert saved["version"] == 2 and saved["algo"]["kind"] == algo
        assert [r["iteration"] for r in read_metrics(tmp_path / algo)] == [1, 2]


@pytest.mark.parametrize("algo", sorted(ALGO_FLAGS))
def test_sigterm_stops_the_run_with_a_checkpoint(tmp_path, algo) -> None:
    """``kill -TERM`` of a ``curiofly train`` process: the iteration in flight ends, a checkpoint is
    written, the exit status is 130, and ``--resume`` continues from it."""
    argv = [*COMMON, *ALGO_FLAGS[algo], "--total-steps", "100000000", "--output.eval-episodes", "0"]
    argv += ["--output.no-tensorboard", "--out", str(tmp_path), "--name", "run"]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "curiofly.cli", "train", *argv],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    run = tmp_path / "run"
    try:
        deadline = time.monotonic() + 120
        while not read_metrics(run) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        assert read_metrics(run), proc.stderr.read() if proc.poll() is not None else "no iteration in 120 s"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "SIGTERM: stopping after this iteration" in err and "continue with: curiofly train --resume" in err
    state = load_checkpoint(latest_checkpoint(run))
    rows = read_metrics(run)
    assert state["counters"]["iteration"] == rows[-1]["iteration"] == len(rows)
    assert state["counters"]["env_steps"] == rows[-1]["env_steps"]
    more = rows[-1]["env_steps"] + 64
    assert train_cli(["--resume", str(run), "--total-steps", str(more), "--output.eval-episodes", "0"]) == 0
    assert read_metrics(run)[-1]["iteration"] == len(rows) + 1
