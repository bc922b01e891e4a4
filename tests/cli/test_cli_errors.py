"""The command lines' answers to what they cannot do: exit 2 with a message that says what to do
(``curiofly validate physics``: exit 1 when a check fails), and the eval verb's exact rates."""

from __future__ import annotations

import json

import pytest
import torch

from curiofly.cli import main as curiofly
from curiofly.train import checkpoint as ckpt

TINY = "--task hover --total-steps 64 --num-envs 4 --steps-per-env 16 --ppo.epochs 1"
TINY += " --output.eval-episodes 0 --output.no-progress --output.no-tensorboard"


def train(tmp_path, *extra: str) -> int:
    return curiofly(["train", *TINY.split(), *extra, "--out", str(tmp_path)])


@pytest.fixture
def ppo_run(tmp_path, patch_build_env):
    """A finished one-iteration PPO run folder (fake env)."""
    assert train(tmp_path, "--name", "run") == 0
    return tmp_path / "run"


def test_resume_without_a_checkpoint_starts_the_run_over(ppo_run, capsys) -> None:
    """A run killed before its first checkpoint: --resume runs it from the start (the same run)."""
    for path in ckpt.checkpoint_paths(ppo_run):
        path.unlink()
    assert curiofly(["train", "--resume", str(ppo_run)]) == 0
    assert "no checkpoint yet: starting the run over" in capsys.readouterr().err
    assert [p.name for p in ckpt.checkpoint_paths(ppo_run)] == ["ckpt_0000001.pt"]


def test_resume_with_another_algo_is_refused(ppo_run, capsys) -> None:
    resume = ["train", "--resume", str(ppo_run), "--algo", "ppo-hcm", "--hcm.segment-length", "4"]
    assert curiofly(resume) == 2
    err = capsys.readouterr().err
    assert "--algo ppo" in err and "keeps its --algo" in err


def test_loading_a_checkpoint_with_other_value_heads_names_the_mismatch(ppo_run, fake_env_cls) -> None:
    from curiofly.bench.train import ZeroCuriosity
    from curiofly.train.cli import resume_config
    from curiofly.train.trainer import Trainer

    two_heads = Trainer(resume_config(str(ppo_run)), env=fake_env_cls(4), curiosity=ZeroCuriosity())
    with pytest.raises(ValueError, match="value heads.*--algo"):
        two_heads.load_state_dict(ckpt.load_checkpoint(ppo_run))


def test_resume_from_a_checkpoint_of_another_format(ppo_run, capsys) -> None:
    path = ckpt.latest_checkpoint(ppo_run)
    state = torch.load(path, weights_only=False)
    torch.save({**state, "format": 999}, path)
    assert curiofly(["train", "--resume", str(ppo_run), "--total-steps", "128"]) == 2
    assert "format 999" in capsys.readouterr().err


def test_resume_on_a_folder_without_config_json(tmp_path, capsys) -> None:
    assert curiofly(["train", "--resume", str(tmp_path)]) == 2
    assert "no config.json" in capsys.readouterr().err


def test_eval_of_a_run_of_another_config_schema(ppo_run, capsys) -> None:
    config = ppo_run / "config.json"
    data = json.loads(config.read_text())
    config.write_text(json.dumps({**data, "version": 1}))
    assert curiofly(["eval", str(ppo_run)]) == 2
    assert "schema version 1" in capsys.readouterr().err


def test_unknown_preset(tmp_path, capsys) -> None:
    assert curiofly(["train", "--preset", "nonesuch", "--out", str(tmp_path)]) == 2
    assert "--preset must be one of" in capsys.readouterr().err


def test_unknown_algo(tmp_path, capsys) -> None:
    assert train(tmp_path, "--algo", "ppo-xyz") == 2
    assert "--algo must be one of" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["fly"], ["bench"], ["bench", "nothing"], ["validate", "chemistry"]])
def test_unknown_verb_exits_2_with_the_usage(argv, capsys) -> None:
    assert curiofly(argv) == 2
    assert capsys.readouterr().err


@pytest.mark.parametrize("passed", [True, False])
def test_validate_physics_exit_status_follows_the_checks(monkeypatch, capsys, passed: bool) -> None:
    import curiofly.validate.physics as physics

    results = [
        physics.CheckResult("hover", True, 1.0, 1.0, 0.1),
        physics.CheckResult("fall", passed, 2.0, 1.0, 0.1),
    ]
    monkeypatch.setattr(physics, "run_checks", lambda *args, **kwargs: results)
    assert curiofly(["validate", "physics", "--no-mujoco", "--json"]) == (0 if passed else 1)
    out = capsys.readouterr().out
    assert json.loads(out.strip().splitlines()[-1])["passed"] is passed
    assert ("FAIL" in out) is not passed


def test_eval_reports_each_outcome_rate_exactly(tmp_path, patch_outcome_env, capsys) -> None:
    """`curiofly eval --json` on an env whose copies succeed / crash / hit / time out by index."""
    assert train(tmp_path, "--name", "run") == 0
    capsys.readouterr()
    assert curiofly(["eval", str(tmp_path / "run"), "--episodes", "8", "--json"]) == 0
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last["episodes"] == 8
    rates = {k: last[k] for k in ("success_rate", "crash_rate", "obstacle_hit_rate", "timeout_rate")}
    assert rates == {"success_rate": 0.25, "crash_rate": 0.5, "obstacle_hit_rate": 0.25, "timeout_rate": 0.25}
    saved = json.loads(next((tmp_path / "run" / "eval").glob("eval_*-8ep-*.json")).read_text())
    assert {k: saved[k] for k in rates} == rates
