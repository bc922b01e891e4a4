"""Experiment specs: every key checked, every error names the file and the key; the shipped specs load."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest

from curiofly.grid.spec import SpecError, apply_overrides, load_spec
from curiofly.train.presets import preset_config

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"

BASE = """
[defaults]
preset = "paper"
seeds = [0, 1]
budget = { steps = 4096 }
eval_episodes = 5
[defaults.overrides]
num_envs = 4
[arms.ppo]
algo = "ppo"
"""


def _spec(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "exp.toml"
    path.write_text(text)
    return path


def _error(tmp_path: Path, text: str) -> str:
    with pytest.raises(SpecError) as err:
        load_spec(_spec(tmp_path, text))
    assert str(tmp_path / "exp.toml") in str(err.value)  # every message names the file
    return str(err.value)


def test_cells_take_the_preset_the_overrides_and_the_grids_own_fields(tmp_path: Path) -> None:
    text = BASE + '[arms.hcm]\nalgo = "ppo-hcm"\nseeds = [3]\n[arms.hcm.overrides]\nalgo.ppo.epochs = 2\n'
    spec = load_spec(_spec(tmp_path, text))
    cells = spec.cells(tmp_path / "grid")
    assert [c.key for c in cells] == ["ppo/s0", "ppo/s1", "hcm/s3"]
    hcm = cells[-1].config
    assert hcm.algo_name == "ppo-hcm" and hcm.seed == 3 and hcm.total_steps == 4096
    assert hcm.num_envs == 4 and hcm.algo.ppo.epochs == 2  # defaults' and the arm's overrides (TOML dotted)
    assert hcm.output.eval_episodes == 5
    assert cells[-1].run_dir == (tmp_path / "grid" / "hcm" / "s3").resolve()
    assert cells[0].config.algo.ppo.epochs == preset_config("paper", "ppo").algo.ppo.epochs


@pytest.mark.parametrize(
    "text, names",
    [
        ("nme = 'x'\n" + BASE, ["'nme'", "top level"]),
        (BASE + "seed = [1]\n", ["arms.ppo", "'seed'"]),
        (BASE.replace("budget = { steps = 4096 }", "budget = { step = 4096 }"), ["budget", "'step'"]),
        (BASE + '[arms.ppo.overrides]\n"algo.ppo.epoch" = 3\n', ["arms.ppo.overrides", "'epoch'", "epochs"]),
        (BASE + '[arms.ppo.overrides]\n"algo.ppo.epochs" = "3"\n', ["'algo.ppo.epochs'", "int"]),
        (BASE + '[arms.ppo.overrides]\n"algo.ppo.gamma" = 2.0\n', ["arms.ppo.overrides", "gamma"]),
        (BASE + "[arms.ppo.overrides]\nseed = 4\n", ["'seed'", "seeds"]),
        (BASE + "[arms.ppo.overrides]\ntotal_steps = 4\n", ["'total_steps'", "budget"]),
        (BASE.replace('algo = "ppo"', 'algo = "ppo"\ntwo_heads = true'), ["'two_heads'"]),
        (BASE.replace('algo = "ppo"', 'algo = "dqn"'), ["arms.ppo.algo", "'dqn'"]),
        (BASE.replace("seeds = [0, 1]", "seeds = [0, 0]"), ["seeds", "twice"]),
        (BASE.replace("eval_episodes = 5", "eval_episodes = 0"), ["eval_episodes", ">= 1"]),
        ("[defaults]\nseeds = [0]\n", ["arms", "at least one"]),
        ("arms = 3 = 4", ["not valid TOML"]),
        (BASE + 'unset = "task.reward_yaw_radius"\n', ["arms.ppo.unset", "list"]),
        (BASE + 'unset = ["algo.ppo.epochs"]\n', ["arms.ppo.overrides", "epochs"]),
        (BASE + 'unset = ["num_envs"]\n', ["arms.ppo.overrides", "num_envs", "got None"]),
        (
            BASE + 'unset = ["num_envs"]\n[arms.ppo.overrides]\nnum_envs = 2\n',
            ["arms.ppo.unset", "'num_envs'", "also in the overrides"],
        ),
    ],
)
def test_bad_specs_name_the_key(tmp_path: Path, text: str, names: list[str]) -> None:
    message = _error(tmp_path, text)
    for name in names:
        assert name in message, message


def test_a_wall_clock_budget_sets_the_run_loops_stop(tmp_path: Path) -> None:
    text = BASE.replace("budget = { steps = 4096 }", "budget = { wall_s = 600 }")
    cfg = load_spec(_spec(tmp_path, text)).cells(tmp_path)[0].config
    assert cfg.max_wall_s == 600.0


def test_unset_paths_are_none_and_an_arms_own_overrides_win_over_the_defaults(tmp_path: Path) -> None:
    text = BASE.replace("num_envs = 4", 'num_envs = 4\n"task.reward_yaw_radius" = 2.0')
    text += '[arms.off]\nalgo = "ppo"\nunset = ["task.reward_yaw_radius"]\n'
    text += '[arms.wide]\nalgo = "ppo"\n[arms.wide.overrides]\n"task.reward_yaw_radius" = 3.0\n'
    cells = {c.arm.name: c.config for c in load_spec(_spec(tmp_path, text)).cells(tmp_path) if c.seed == 0}
    assert {n: c.task.reward_yaw_radius for n, c in cells.items()} == {"ppo": 2.0, "off": None, "wide": 3.0}
    assert cells["off"].num_envs == 4  # the defaults' other overrides still apply


def test_overrides_reach_nested_sections_and_keep_tuples() -> None:
    cfg = apply_overrides(preset_config("paper", "ppo-hcm"), {"algo.curiosity.segment_length": 10,
                                                               "task.goal": [0.0, 0.0, 2.0]})  # fmt: skip
    assert cfg.algo.curiosity.segment_length == 10  # type: ignore[union-attr]
    assert cfg.task.goal == (0.0, 0.0, 2.0)


@pytest.mark.parametrize("name", ["smoke", "paper", "fast", "authors", "paper-wall", "paper-1m"])
def test_shipped_specs_load(name: str) -> None:
    spec = load_spec(EXPERIMENTS / f"{name}.toml")
    arms = {a.name: a for a in spec.arms}
    if name == "smoke":
        assert len(spec.cells("/tmp/x")) == 4
        return
    assert {"ppo", "sac", "ppo-icm", "ppo-hcm", "ppo-2head"} <= set(arms)
    assert all(len(a.seeds) == (3 if name == "paper-1m" else 6) for a in spec.arms)
    control = arms["ppo-2head"]
    assert control.algo == "ppo-hcm" and control.overrides["algo.curiosity.alpha"] == 0.0
    assert all(a.preset == name.removesuffix("-wall").removesuffix("-1m") for a in spec.arms)
    if name == "paper-1m":  # equal steps for the PPO arms, a wall-clock budget for SAC
        assert {a.name: (a.steps, a.wall_s) for a in spec.arms} == {
            **{n: (1_000_000, None) for n in ("ppo", "ppo-icm", "ppo-hcm", "ppo-2head")},
            "sac": (None, 600.0),
        }


def _leaves(obj: Any, prefix: str = "") -> dict[str, Any]:
    """A config's every leaf field under its dotted path (the paths a spec's overrides use)."""
    if not dataclasses.is_dataclass(obj):
        return {prefix.removesuffix("."): obj}
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        out.update(_leaves(getattr(obj, f.name), f"{prefix}{f.name}."))
    return out


def test_the_fast_ablation_puts_back_each_change_of_the_preset_to_the_papers_value() -> None:
    # Holds experiments/fast-ablation.toml to the preset: a change added to --preset fast without its
    # ablation arm, an arm that ablates nothing, or a value that is not the paper's, fails here.
    spec = load_spec(EXPERIMENTS / "fast-ablation.toml")
    fast, paper = (_leaves(preset_config(p, "ppo", "l2fc")) for p in ("fast", "paper"))
    changes = {k for k in fast if fast[k] != paper[k] and k != "preset" and not k.startswith("output.")}
    arms = {a.name: a for a in spec.arms}
    assert arms.pop("fast").overrides == {}
    ablated: set[str] = set()
    for arm in arms.values():
        assert arm.algo == "ppo" and arm.preset == "fast" and arm.overrides, arm.name
        assert {k: paper[k] for k in arm.overrides} == arm.overrides, arm.name
        assert not ablated & set(arm.overrides), arm.name  # each change in one arm only
        ablated |= set(arm.overrides)
    assert ablated == changes


def test_the_fast_long_spec_runs_the_three_ppo_algorithms_and_puts_back_each_change_to_fasts_value() -> None:
    spec = load_spec(EXPERIMENTS / "fast-long.toml")
    long, fast = (_leaves(preset_config(p, "ppo", "l2fc")) for p in ("fast-long", "fast"))
    changes = {k for k in long if long[k] != fast[k] and k not in ("preset", "total_steps")}
    arms = {a.name: a for a in spec.arms}
    assert {(a.preset, a.seeds, a.steps) for a in spec.arms} == {("fast-long", (0,), 24_000_000)}
    assert {n: arms.pop(n).algo for n in ("ppo", "ppo-icm", "ppo-hcm")} == {
        "ppo": "ppo", "ppo-icm": "ppo-icm", "ppo-hcm": "ppo-hcm"
    }  # fmt: skip
    ablated: set[str] = set()
    for arm in arms.values():
        assert arm.algo == "ppo" and arm.overrides and {k: fast[k] for k in arm.overrides} == arm.overrides
        ablated |= set(arm.overrides)
    assert ablated == changes


def test_the_collision_spec_pairs_the_preset_with_and_without_the_features_seed_by_seed() -> None:
    """experiments/fast-collision.toml: the same seeds, budget and evaluation in every arm; the features
    (part of --preset fast) off in the one arm that ablates them, nothing else changed from the preset."""
    spec = load_spec(EXPERIMENTS / "fast-collision.toml")
    arms = {a.name: a for a in spec.arms}
    assert set(arms) == {"ppo", "ppo-no-collision", "ppo-hcm"}
    assert {(a.preset, a.seeds, a.steps) for a in spec.arms} == {("fast", (0, 1, 2, 3), 16_000_000)}
    assert arms["ppo"].overrides == arms["ppo-hcm"].overrides == {}
    assert arms["ppo-no-collision"].overrides == {"algo.net.collision_features": False}
    assert arms["ppo-hcm"].algo == "ppo-hcm"
    for cell in spec.cells("/tmp/x"):  # the override reaches the config each run trains with
        want = cell.arm.name != "ppo-no-collision"
        assert cell.config.algo.net.collision_features == want, cell.key  # type: ignore[union-attr]
        assert cell.arm.eval_seed == 424242 and cell.config.seed == cell.seed
