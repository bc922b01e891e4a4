"""Every script under benchmarks/ runs end to end at tiny sizes (so that none can rot unnoticed)."""

import importlib.util
import json
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"

# script -> tiny arguments (no torch.compile waits); every script under benchmarks/ must be listed
TINY_ARGS = {
    "sb3_ppo_compare.py": [
        "--task",
        "hover",
        "--num-envs",
        "2",
        "--steps-per-env",
        "64",
        "--iterations",
        "1",
        "--rounds",
        "2",
        "--no-peaks",
        "--warmup",
        "0",
        "--epochs",
        "1",
        "--minibatch-size",
        "64",
        "--env-compile",
        "off",
        "--json",
    ],  # fmt: skip
    "sim_accuracy_speed.py": ["--num-envs", "4", "--count", "1", "--steps", "3", "--eager", "--only", "1"],
    "sim_abuse.py": ["--steps", "64", "--num-envs", "16", "--horizon", "4"],
    "soak.py": [
        "--minutes",
        "0",
        "--iterations",
        "1",
        "--episodes",
        "1",
        "--num-envs",
        "2",
        "--steps-per-env",
        "8",
        "--time-limit",
        "10",
    ],  # fmt: skip
    "hcm_train_ab.py": [
        "--rounds",
        "1",
        "--steps",
        "1",
        "--batch-size",
        "8",
        "--segments",
        "64",
        "--no-peaks",
        "--json",
    ],
    "sac_scaling.py": ["--task", "hover", "--grid", "2:1", "--steps", "8", "--json"],
    "ppo_update_ab.py": [
        "--task",
        "hover",
        "--num-envs",
        "2",
        "--steps-per-env",
        "64",
        "--iterations",
        "1",
        "--epochs",
        "1",
        "--minibatch-size",
        "64",
        "--step-reps",
        "1",
        "--env-compile",
        "off",
        "--json",
    ],  # fmt: skip
}


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(f"benchmarks_{path.stem}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_benchmark_has_a_smoke_test():
    assert sorted(p.name for p in BENCHMARKS.glob("*.py")) == sorted(TINY_ARGS)


@pytest.mark.parametrize("script", sorted(TINY_ARGS))
def test_benchmark_runs_at_tiny_size(script, capsys):
    _load(BENCHMARKS / script).main(TINY_ARGS[script])
    last = capsys.readouterr().out.strip().splitlines()[-1]
    json.loads(last)  # each script ends with one JSON line


def test_sb3_compare_alternates_rounds_and_reports_the_median_ratio(capsys):
    """Each round times both libraries; the ratio is the median of the rounds' own ratios."""
    _load(BENCHMARKS / "sb3_ppo_compare.py").main(TINY_ARGS["sb3_ppo_compare.py"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(out["curiofly"]) == len(out["sb3"]) == len(out["round_ratios"]) == 2
    pairs = zip(out["curiofly"], out["sb3"], strict=True)
    ratios = [o["env_steps_per_s"] / b["env_steps_per_s"] for o, b in pairs]
    assert out["round_ratios"] == pytest.approx(ratios)
    assert out["ratio"] == pytest.approx(sum(ratios) / 2)  # the median of two


def test_hcm_train_ab_times_a_git_revision_beside_this_checkout(capsys):
    """Against HEAD both variants run the same number of rounds of the same work."""
    args = ["--baseline", "HEAD", "--rounds", "2", "--steps", "1", "--batch-size", "8", "--segments", "64"]
    _load(BENCHMARKS / "hcm_train_ab.py").main([*args, "--no-peaks", "--json"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(out["baseline"]["rounds_ms"]) == len(out["this"]["rounds_ms"]) == 2
    assert out["speedup"] > 0 and out["step_gflop"] > 0


def test_sb3_compare_rejects_zero_rounds():
    with pytest.raises(SystemExit):
        _load(BENCHMARKS / "sb3_ppo_compare.py").main(["--rounds", "0"])
