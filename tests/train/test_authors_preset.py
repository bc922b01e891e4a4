"""``--preset authors``: the paper's comparison as the authors' code ran it (SPEC §10), for every algorithm.

Each algorithm gets a short run on the real L2FC env (2 iterations, tiny networks, env compile off)."""

import csv
import json

import pytest

from curiofly.curiosity import HCMConfig
from curiofly.train.cli import main as train_cli
from curiofly.train.cli import parse_config
from curiofly.train.config import PPOAlgo, TrainConfig, config_from_dict
from curiofly.train.presets import AUTHORS, PRESETS, preset_config

TINY = [
    "--task", "l2fc", "--steps-per-env", "32", "--total-steps", "128", "--threads", "1",
    "--env-compile", "off", "--ppo.epochs", "1", "--ppo.minibatch-size", "32",
    "--output.eval-episodes", "1", "--output.no-progress", "--output.no-tensorboard",
]  # fmt: skip
TINY_CURIOSITY = {
    "ppo": [],
    "ppo-icm": ["--icm.hidden", "16", "--icm.train-steps", "2", "--icm.batch-size", "8"],
    "ppo-hcm": [
        "--hcm.segment-length", "16", "--hcm.ensemble-size", "2", "--hcm.hidden", "16",
        "--hcm.train-steps", "2", "--hcm.batch-size", "8",
    ],
}  # fmt: skip
SAC_TINY = [
    "--task", "l2fc", "--total-steps", "128", "--window-steps", "64", "--threads", "1",
    "--env-compile", "off", "--sac.batch-size", "16", "--sac.net-arch", "16", "16",
    "--sac.buffer-size", "1000", "--sac.learning-starts", "32", "--output.eval-episodes", "1",
    "--output.no-progress", "--output.no-tensorboard",
]  # fmt: skip


def test_the_preset_turns_on_every_switch_of_the_authors_code():
    cfg = preset_config("authors", "ppo-hcm")
    task = cfg.task
    assert (task.action_repeat, task.action_resolution, task.position_truncation) == (2, 0.01, 0.01)
    assert task.yaw_target == "authors" and task.success_yaw_signed and task.terminal_reward == "authors"
    assert task.hold_across_episodes and task.hold_steps == 100 and not task.hold_consecutive
    assert not task.obstacle_check_first and task.obstacle_accumulator == "leaky"
    assert task.goal_distance_obs == "3d"  # the code's 3-D distance (the paper's text says XY)
    assert (cfg.num_envs, cfg.algo.steps_per_env, cfg.algo.horizon_reset) == (1, 512, True)
    assert cfg.algo.ppo.success_delta == "authors" and cfg.algo.ppo.grad_clip == "per-tensor"
    assert not cfg.algo.net.learn_log_std
    h = cfg.algo.curiosity
    assert h.cross_episodes and not h.carry_over and h.ensemble_average == "first" and h.alpha == 2.4
    assert (h.bonus_form, h.reward_segment, h.compute_dtype) == ("code", "code", "float32")
    assert preset_config("authors", "ppo-icm").algo.curiosity.variant == "authors"
    assert cfg.vehicle.mass == 0.731 and cfg.sim.motor_substeps == 1
    hover = preset_config("authors", "ppo-hcm", "hover").task
    assert hover.terminal_reward == "authors" and hover.hold_steps == 100
    for algo in ("ppo", "ppo-icm", "sac"):
        assert preset_config("authors", algo).task.hold_steps == 200
    assert preset_config("authors", "ppo").task == AUTHORS.l2fc and PRESETS["authors"] is AUTHORS
    assert preset_config("paper", "ppo-hcm").task == PRESETS["paper"].l2fc  # no per-algorithm hold there
    with pytest.raises(ValueError, match="--preset"):
        preset_config("nope")


def test_the_paper_preset_keeps_every_switch_off():
    task = PRESETS["paper"].l2fc
    assert (task.action_resolution, task.position_truncation, task.yaw_target) == (0.0, 0.0, "atan2")
    assert task.terminal_reward == "replace" and not task.hold_across_episodes and task.obstacle_check_first
    assert task.obstacle_accumulator == "episode" and not task.success_yaw_signed
    assert not PRESETS["paper"].horizon_reset and PRESETS["paper"].ppo.success_delta == "standard"


def test_command_line_hold_follows_the_algorithm_and_flags_override():
    assert parse_config(["--preset", "authors", "--algo", "ppo-hcm"]).task.hold_steps == 100
    assert parse_config(["--preset", "authors", "--algo", "ppo-icm"]).task.hold_steps == 200
    cfg = parse_config(["--preset=authors", "--algo=ppo-hcm", "--l2fc.hold-steps", "150"])
    assert cfg.task.hold_steps == 150 and cfg.preset == "authors"
    sac = parse_config(["--algo", "sac", "--preset", "authors", "--task", "l2fc"])
    assert sac.task == AUTHORS.l2fc and sac.algo.window_steps == 512 and sac.num_envs == 1
    assert sac.vehicle == AUTHORS.vehicle and sac.sim == AUTHORS.sim and sac.preset == "authors"


def test_horizon_reset_with_hcm_carry_over_and_episode_bound_segments_is_refused():
    with pytest.raises(ValueError, match="horizon_reset"):
        PPOAlgo(curiosity=HCMConfig(), horizon_reset=True)
    TrainConfig(algo=PPOAlgo(horizon_reset=True))


@pytest.mark.parametrize("algo", ["ppo", "ppo-icm", "ppo-hcm"])
def test_short_run_of_each_ppo_algorithm_with_the_authors_preset(tmp_path, algo):
    args = ["--preset", "authors", "--algo", algo, *TINY, *TINY_CURIOSITY[algo]]
    assert train_cli([*args, "--out", str(tmp_path), "--name", "run"]) == 0
    run = tmp_path / "run"
    saved = json.loads((run / "config.json").read_text())
    assert saved["preset"] == "authors" and config_from_dict(TrainConfig, saved).algo_name == algo
    assert saved["task"]["kind"] == "l2fc" and saved["task"]["hold_steps"] == (
        100 if algo == "ppo-hcm" else 200
    )
    assert saved["algo"]["horizon_reset"] and saved["task"]["terminal_reward"] == "authors"
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    # 2 x (1 copy x 32 agent steps x action repeat 2) environment steps
    assert [int(r["iteration"]) for r in rows] == [1, 2] and int(rows[-1]["env_steps"]) == 128
    if algo != "ppo":
        assert rows[-1]["reward/int"] != ""


def test_short_sac_run_with_the_authors_preset(tmp_path):
    assert train_cli(["--algo", "sac", "--preset", "authors", *SAC_TINY, "--out", str(tmp_path),
                      "--name", "run"]) == 0  # fmt: skip
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert saved["preset"] == "authors" and saved["task"]["hold_steps"] == 200
    assert saved["task"]["obstacle_accumulator"] == "leaky" and saved["vehicle"]["mass"] == 0.731
    rows = list(csv.DictReader(open(tmp_path / "run" / "metrics.csv")))
    # the budget counts environment steps: 128 = 2 windows of 32 agent steps x action repeat 2
    assert [int(r["iteration"]) for r in rows] == [1, 2] and int(rows[-1]["env_steps"]) == 128


SWITCHES = [
    "--l2fc.action-resolution", "--l2fc.position-truncation", "--l2fc.goal-distance-obs",
    "--l2fc.yaw-target", "--l2fc.success-yaw-signed", "--l2fc.terminal-reward",
    "--l2fc.hold-across-episodes", "--l2fc.obstacle-check-first", "--l2fc.obstacle-accumulator",
    "--ppo.success-delta", "--horizon-reset", "--hcm.ensemble-average", "--hcm.reward-segment",
    "--hcm.bonus-form", "--hcm.cross-episodes", "--icm.variant", "--vehicle.ground-rest-height",
    "--l2fc.stagger-sectors", "--hover.spawn-min-z", "--hcm.compute-dtype",
]  # fmt: skip


def test_every_switch_is_named_in_help_and_in_the_paper_vs_code_doc(capsys):
    from pathlib import Path

    doc = (Path(__file__).parents[2] / "docs" / "paper-vs-code.md").read_text()
    help_text = ""
    for selection in (["--algo", "ppo-hcm"], ["--algo", "ppo-icm"], ["--task", "hover"]):
        with pytest.raises(SystemExit):
            parse_config([*selection, "--help"])
        help_text += capsys.readouterr().out
    for flag in SWITCHES:
        assert flag in help_text, flag
        no = flag.replace(".", ".no-", 1) if "." in flag else flag
        assert flag in doc or no in doc, flag


def test_evaluation_scores_the_tasks_own_success_rule():
    """The authors' 100-step, never-restarted counter of PPO+HCM is a training setting: eval uses SPEC's."""
    from curiofly.train.evaluate import scoring_config

    trained = preset_config("authors", "ppo-hcm")
    scored = scoring_config(trained).task
    assert (scored.hold_steps, scored.hold_across_episodes, scored.hold_consecutive) == (200, False, False)
    assert scored.terminal_reward == "authors" and scored.action_repeat == 2  # the rest of the task stays
    assert scoring_config(TrainConfig()) == TrainConfig()
