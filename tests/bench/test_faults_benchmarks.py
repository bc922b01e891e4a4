"""The fault benchmarks in the suite: the simulator abused for 10^5 steps gives no non-finite state;
the soak runs its train / checkpoint / evaluate / resume cycle and reports RSS and open-file drift."""

from __future__ import annotations

import importlib.util
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"benchmarks_{name}", BENCHMARKS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_simulator_abused_for_1e5_steps_stays_finite() -> None:
    out = _load("sim_abuse").abuse(100_000, num_envs=2048, horizon=25, seed=1)
    assert out["steps"] >= 100_000
    assert out["non_finite"] == 0, out["non_finite_by_pattern"]
    assert out["max_abs_velocity_m_s"] > 10.0  # the states were abusive: fast, anywhere


def test_the_soak_reports_memory_and_file_drift(monkeypatch) -> None:
    import curiofly.viz.run_figure as run_figure

    monkeypatch.setattr(run_figure, "plot_run_overview", lambda run_dir: None)  # seconds, tested in viz/
    out = _load("soak").soak(0.0, 1.0, iterations=1, episodes=1, num_envs=2, steps_per_env=16, time_limit=20)
    assert out["cycles"] == 1 and len(out["samples"]) == 1
    assert out["rss_mb_baseline"] > 0 and out["open_files_baseline"] > 0
    assert out["rss_drift_percent"] == 0.0
