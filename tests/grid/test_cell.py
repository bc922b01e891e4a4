"""A cell's state read from its run folder, and the two-head control trained through `run_cell`."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import torch

from curiofly.grid.cell import CELL_RECORD, cell_record, cell_status, run_cell
from curiofly.grid.spec import load_spec
from curiofly.train.checkpoint import latest_checkpoint, load_checkpoint
from curiofly.train.config import config_to_dict
from curiofly.train.logger import read_metrics

TINY = """
[defaults]
task = "l2fc"
seeds = [0]
budget = { steps = 128 }
eval_episodes = 2
[defaults.overrides]
num_envs = 4
env_compile = "off"
"algo.steps_per_env" = 32
"algo.ppo.epochs" = 1
"task.time_limit" = 100
"output.tensorboard" = false
"output.progress" = false
"output.eval_trajectories" = 0
[arms.ppo-2head]
algo = "ppo-hcm"
[arms.ppo-2head.overrides]
"algo.curiosity.alpha" = 0.0
"algo.curiosity.segment_length" = 10
"algo.curiosity.ensemble_size" = 1
"algo.curiosity.buffer_size" = 256
"algo.curiosity.train_steps" = 2
"algo.curiosity.batch_size" = 16
"""


def _cell(tmp_path: Path, text: str = TINY):
    spec_path = tmp_path / "tiny.toml"
    spec_path.write_text(text)
    return load_spec(spec_path).cells(tmp_path / "grid")[0]


def _write_config(cell, cfg) -> None:
    cell.run_dir.mkdir(parents=True)
    (cell.run_dir / "config.json").write_text(json.dumps(config_to_dict(cfg)))
    (cell.run_dir / CELL_RECORD).write_text(json.dumps(cell_record(cell)))


def test_states_from_the_folder(tmp_path: Path) -> None:
    cell = _cell(tmp_path)
    assert cell_status(cell).state == "new"
    _write_config(cell, cell.config)
    assert cell_status(cell).state == "unstarted"  # config.json, no checkpoint: killed before the first
    # a step budget not yet reached: interrupted, even beside a summary and an evaluation of that checkpoint
    short = cell.config.num_iterations - 1
    (cell.run_dir / "checkpoints").mkdir()
    (cell.run_dir / "checkpoints" / f"ckpt_{short:07d}.pt").write_bytes(b"")
    (cell.run_dir / "summary.txt").write_text("stopped early\n")
    (cell.run_dir / "eval").mkdir()
    (cell.run_dir / "eval" / f"eval_{short:07d}.json").write_text("{}")
    assert cell_status(cell).state == "interrupted"


def test_a_cell_trained_with_another_config_is_stale_and_says_how(tmp_path: Path) -> None:
    cell = _cell(tmp_path)
    other = dataclasses.replace(cell.config, num_envs=8, threads=2)  # threads: runtime, not a difference
    _write_config(cell, other)
    status = cell_status(cell)
    assert status.state == "stale"
    assert "num_envs (run: 8, spec: 4)" in status.detail and "threads" not in status.detail
    outcome = run_cell(cell, tmp_path / "log.txt")
    assert outcome.action == "failed" and "num_envs" in outcome.detail  # refused, never mixed


def test_two_head_control_trains_a_second_head_on_zero_bonus(tmp_path: Path) -> None:
    cell = _cell(tmp_path)
    outcome = run_cell(cell, tmp_path / "log.txt")
    assert outcome.action == "trained", (outcome, (tmp_path / "log.txt").read_text()[-2000:])
    state = load_checkpoint(latest_checkpoint(cell.run_dir))  # type: ignore[arg-type]
    assert state["num_value_heads"] == 2
    rows = read_metrics(cell.run_dir)
    assert rows and all(r["reward/int"] == 0.0 for r in rows)
    assert "loss/value_int" in rows[-1]  # V_C trained (on returns of r_int = 0)
    assert cell_status(cell).state == "finished"
    assert run_cell(cell, tmp_path / "log.txt").action == "skipped"
    assert torch.get_num_threads() == 1


def test_the_specs_eval_seed_is_a_separate_final_evaluation(tmp_path: Path) -> None:
    cell = _cell(tmp_path, TINY.replace("eval_episodes = 2", "eval_episodes = 2\neval_seed = 77"))
    assert run_cell(cell, tmp_path / "log.txt").action == "trained"
    names = sorted(p.name for p in (cell.run_dir / "eval").glob("eval_*.json"))
    assert names == ["eval_0000001-2ep-seed77.json", "eval_0000001.json"]
    (cell.run_dir / "eval" / "eval_0000001-2ep-seed77.json").unlink()  # killed before it
    assert cell_status(cell).state == "trained"
    outcome = run_cell(cell, tmp_path / "log.txt")
    assert outcome.action == "evaluated" and cell_status(cell).state == "finished"
