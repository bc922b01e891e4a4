"""``--preset fast`` and ``--preset fast-long``: the task stays SPEC's, only the learner and the declared
reward shaping change, and every algorithm runs with them."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import pytest

from curiofly.config import HoverConfig, L2FCConfig, SimConfig, VehicleConfig
from curiofly.train.cli import main as train_cli
from curiofly.train.presets import FAST, FAST_LONG, PRESETS, preset_config

from .test_authors_preset import SAC_TINY, TINY, TINY_CURIOSITY

SHAPING_FIELDS = {
    "reward_lin_vel_weight", "reward_ang_vel_weight", "success_reward", "crash_reward",
    "reward_pos_scale", "reward_att_deg_divisor", "reward_yaw_weight", "reward_yaw_radius",
    "reward_progress_xy_weight", "reward_progress_z_weight", "reward_near_weight", "reward_near_margin",
    "reward_takeoff_weight", "reward_course_weight", "reward_course_horizon", "reward_wall_weight",
    "reward_wall_margin", "reward_overspeed_weight", "reward_speed_limit",
}  # fmt: skip
"""The task fields a preset may change: the reward (issue 12). Everything else is the task itself."""

DOC = Path(__file__).resolve().parents[2] / "docs" / "paper-vs-code.md"


def _changed(a: object, b: object) -> set[str]:
    return {f.name for f in dataclasses.fields(a) if getattr(a, f.name) != getattr(b, f.name)}  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["fast", "fast-long"])
@pytest.mark.parametrize(("task", "default"), [("l2fc", L2FCConfig()), ("hover", HoverConfig())])
def test_the_fast_presets_change_only_the_reward_of_the_task(task, default, name):
    changed = _changed(preset_config(name, "ppo", task).task, default)
    assert changed and changed <= SHAPING_FIELDS, changed - SHAPING_FIELDS
    assert PRESETS[name].sim == SimConfig() and PRESETS[name].vehicle == VehicleConfig()


def test_fast_long_is_fast_with_the_range_features_a_smaller_clip_and_24_m_steps():
    """The runs behind fast-long's figures (docs/results.md) were fast with exactly these flags."""
    assert FAST_LONG.total_steps == 24_000_000 and FAST_LONG.ppo.clip_eps == 0.1 and FAST.ppo.clip_eps == 0.2
    assert FAST_LONG.net.range_features == 24 and FAST.net.range_features == 0
    same = dataclasses.replace(
        FAST_LONG,
        total_steps=FAST.total_steps,
        ppo=FAST.ppo,
        net=dataclasses.replace(FAST_LONG.net, range_features=0),
    )
    assert same == FAST
    for algo in ("ppo", "ppo-icm", "ppo-hcm"):
        cfg = preset_config("fast-long", algo, "l2fc")
        assert cfg.algo.ppo.clip_eps == 0.1 and cfg.algo.net.range_features == 24  # type: ignore[union-attr]


@pytest.mark.parametrize("name", ["fast", "fast-long"])
def test_every_change_of_the_fast_presets_is_declared_in_the_paper_vs_code_doc(name):
    paper, fast = PRESETS["paper"], PRESETS[name]
    names = _changed(fast.l2fc, paper.l2fc) | _changed(fast.hover, paper.hover)
    names |= {f"ppo.{n}" for n in _changed(fast.ppo, paper.ppo)}
    names |= {f"net.{n}" for n in _changed(fast.net, paper.net)}
    names |= {f"hcm.{n}" for n in _changed(fast.hcm, paper.hcm)} | {
        f"icm.{n}" for n in _changed(fast.icm, paper.icm)
    }
    names |= {n for n in ("num_envs", "steps_per_env") if getattr(fast, n) != getattr(paper, n)}
    doc = DOC.read_text()
    flags = {"--" + n.replace("_", "-") if "." in n else n for n in names}
    missing = [n for n in names if n.split(".")[-1].replace("_", "-") not in doc and n not in doc]
    assert not missing, f"not in docs/paper-vs-code.md: {missing} ({flags})"


@pytest.mark.parametrize(("preset", "algo"), [("fast", "ppo"), ("fast", "ppo-hcm"), ("fast-long", "ppo-hcm")])
def test_short_run_with_the_fast_presets(tmp_path, preset, algo):
    args = ["--preset", preset, "--algo", algo, *TINY, *TINY_CURIOSITY[algo], "--num-envs", "2"]
    assert train_cli([*args, "--out", str(tmp_path), "--name", "run"]) == 0
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["preset"] == preset and saved["task"]["reward_progress_z_weight"] == 5.0
    assert saved["algo"]["net"]["range_features"] == (24 if preset == "fast-long" else 0)
    rows = list(csv.DictReader(open(tmp_path / "run" / "metrics.csv")))
    assert int(rows[-1]["env_steps"]) >= 128 and rows[-1]["reward/r_prog"] != ""  # HCM: + its lookahead


def test_short_sac_run_with_the_fast_preset(tmp_path):
    assert train_cli(["--algo", "sac", "--preset", "fast", *SAC_TINY, "--out", str(tmp_path),
                      "--name", "run"]) == 0  # fmt: skip
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["task"]["success_reward"] == 20000.0 and saved["task"]["reward_near_weight"] == 2.0
    assert saved["task"]["reward_takeoff_weight"] == 50.0 and saved["task"]["reward_wall_weight"] == 1.0


def test_the_fast_presets_collision_features_are_on_and_inert_on_hover():
    # Hover has no obstacles: its observation's obstacle slots are zeros, so the features the preset
    # appends are constant zeros there (the normaliser maps them to 0) and change nothing Hover learns.
    import torch

    from curiofly.envs import make_env
    from curiofly.nets.obs_features import collision_features

    assert preset_config("fast", "ppo", "l2fc").algo.net.collision_features  # type: ignore[union-attr]
    assert preset_config("fast", "ppo", "hover").algo.net.collision_features  # type: ignore[union-attr]
    env = make_env("hover", 8, compile=False, seed=0)
    obs, _ = env.reset(seed=0)
    gen = torch.Generator().manual_seed(0)
    for _ in range(30):
        obs = env.step(torch.rand(8, 4, generator=gen) * 2 - 1)[0]
        assert torch.equal(collision_features(obs), torch.zeros(8, 6))


@pytest.mark.parametrize("algo", ["ppo", "ppo-icm", "ppo-hcm"])
def test_the_fast_preset_discounts_l2fc_at_0998_and_hover_at_0995(algo):
    """L2FC's flights take 10-20 s, Hover's spawns are within 2 m of the goal (docs/paper-vs-code.md)."""
    assert preset_config("fast", algo, "l2fc").algo.ppo.gamma == 0.998
    assert preset_config("fast", algo, "hover").algo.ppo.gamma == 0.995
    assert preset_config("paper", algo, "hover").algo.ppo.gamma == 0.99  # no task override elsewhere


@pytest.mark.parametrize("task", ["l2fc", "hover"])
def test_the_fast_preset_shuffles_the_obstacle_slots_in_training_only(task):
    from curiofly.train.evaluate import build_eval_env
    from curiofly.train.obstacle_shuffle import ObstacleShuffle
    from curiofly.train.trainer import Trainer

    cfg = dataclasses.replace(preset_config("fast", "ppo", task), num_envs=2, env_compile="off")
    assert cfg.algo.net.obstacle_order == "shuffle"  # type: ignore[union-attr]
    assert isinstance(Trainer(cfg).env, ObstacleShuffle)
    assert not isinstance(build_eval_env(cfg, 2, 0), ObstacleShuffle)  # evaluation: the task's order


def test_the_fast_long_presets_range_features_are_on_for_hover_too():
    """One preset for both tasks: Hover gets the 24 rays as well, where they read 0 on every step
    (its obstacle slots are empty; tests/nets/test_obs_features.py), so they change nothing it learns."""
    for task in ("l2fc", "hover"):
        assert preset_config("fast-long", "ppo", task).algo.net.range_features == 24  # type: ignore[union-attr]
