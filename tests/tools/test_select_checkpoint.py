"""tools/select_checkpoint.py: the ranking rule, and a choice between a trained and a broken policy."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from .conftest import ROOT, load_tool


def _row(steps: float, success: float, crash: float) -> dict:
    return {"train_env_steps": steps, "success_rate": success, "crash_rate": crash}


def test_the_best_row_is_the_highest_success_then_the_fewest_crashes_then_the_latest():
    best = load_tool("select_checkpoint").best
    assert best([_row(1, 0.8, 0.2), _row(2, 0.9, 0.1), _row(3, 0.7, 0.3)])["train_env_steps"] == 2
    assert best([_row(1, 0.8, 0.1), _row(2, 0.8, 0.2)])["train_env_steps"] == 1  # fewer crashes
    assert best([_row(1, 0.8, 0.2), _row(2, 0.8, 0.2)])["train_env_steps"] == 2  # later on a tie
    with pytest.raises(ValueError, match="no checkpoints"):
        best([])


def test_it_chooses_the_shipped_policy_over_a_broken_copy_of_it(tmp_path, capsys):
    """Two checkpoints of models/l2fc: the policy itself (iteration 5) and, later, the same with its
    output layer zeroed (constant actions: every flight crashes). The choice must be the earlier one."""
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    shutil.copy(ROOT / "models" / "l2fc" / "config.json", run / "config.json")
    state = torch.load(ROOT / "models" / "l2fc" / "policy.pt", weights_only=False)
    torch.save(state, run / "checkpoints" / "ckpt_0000005.pt")
    later = state["counters"]["env_steps"] + 1
    state["counters"] = {**state["counters"], "iteration": 9, "env_steps": later}
    state["model"]["policy.out.weight"].zero_()
    state["model"]["policy.out.bias"].zero_()
    torch.save(state, run / "checkpoints" / "ckpt_0000009.pt")
    tool = load_tool("select_checkpoint")
    assert tool.main([str(run), "--seed", "7", "--episodes", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [Path(r["checkpoint"]).name for r in out["rows"]] == ["ckpt_0000005.pt", "ckpt_0000009.pt"]
    assert Path(out["best"]["checkpoint"]).name == "ckpt_0000005.pt"
    assert out["rows"][0]["success_rate"] > 0 and out["rows"][1]["success_rate"] == 0.0
    # --min-steps past the first leaves only the broken one, which is then the choice
    assert tool.main([str(run), "--seed", "7", "--episodes", "4", "--json", "--min-steps", str(later)]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [Path(r["checkpoint"]).name for r in out["rows"]] == ["ckpt_0000009.pt"]


def test_bad_input_names_the_field(tmp_path, capsys):
    tool = load_tool("select_checkpoint")
    with pytest.raises(SystemExit):
        tool.main([str(tmp_path), "--seed", "7", "--episodes", "0"])
    assert "--episodes must be >= 1" in capsys.readouterr().err
    assert tool.main([str(tmp_path), "--seed", "7"]) == 2
    assert "no ckpt_<iteration>.pt" in capsys.readouterr().err
