"""`curiofly distill`: teacher assignment, the executed-action loss, labelled rollouts, and a policy
distilled into itself, which must come out unchanged."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch

from curiofly.cli import main as cli_main
from curiofly.config import L2FCConfig
from curiofly.distill import (
    DistillArgs,
    action_loss,
    assign_teachers,
    distill,
    first_flights,
    label_rollout,
    task_mismatch,
)
from curiofly.envs import make_env
from curiofly.train.evaluate import load_policy

MODEL = Path(__file__).resolve().parents[1] / "models" / "l2fc"


def test_each_spawn_goes_to_the_first_teacher_that_solves_it():
    solved = torch.tensor(
        [
            [0, 1, 0, 0, 1],
            [1, 1, 0, 0, 0],
            [1, 0, 0, 1, 1],
        ],
        dtype=torch.bool,
    )
    assert assign_teachers(solved).tolist() == [1, 0, 0, 2, 0]  # spawn 2: none solves it -> teacher 0
    counts = torch.tensor([[1, 3, 0, 2], [3, 3, 0, 1], [2, 1, 0, 2]])  # successes over 3 noise draws
    assert assign_teachers(counts).tolist() == [1, 0, 0, 0]  # the most reliable, the first on a tie
    with pytest.raises(ValueError, match="teachers, spawns"):
        assign_teachers(torch.ones(4, dtype=torch.bool))


def test_the_loss_scores_the_executed_action_and_pulls_saturated_means_back():
    mean = torch.tensor([[13.0, 13.0, 0.2, -3.0]], requires_grad=True)
    label = torch.tensor([[1.0, 0.5, 0.5, -1.0]])
    loss = action_loss(mean, label)
    # executed (1, 1, 0.2, -1): errors (0, 0.5, -0.3, 0) -> (0.25 + 0.09) / 4
    assert loss.item() == pytest.approx(0.34 / 4)
    loss.backward()
    assert mean.grad is not None
    # d/dmean of err^2 / 4, straight through the clip: 2 err / 4
    assert mean.grad[0].tolist() == pytest.approx([0.0, 0.25, -0.15, 0.0])
    rows = torch.tensor([[0.5, 0.5, 0.5, 0.5], [0.0, 0.0, 0.0, 0.0]])  # errors^2 0.25 and 0 per entry
    weighted = action_loss(rows, torch.zeros(2, 4), torch.tensor([3.0, 1.0]))
    assert weighted.item() == pytest.approx(3 * 0.25 / 4)


def test_a_teacher_must_fly_in_the_students_task():
    from curiofly.train.config import TrainConfig

    base = TrainConfig(task=L2FCConfig())
    shaped = dataclasses.replace(base, task=dataclasses.replace(base.task, success_reward=5000.0))
    assert task_mismatch(base, shaped) == ""  # reward shaping only: what the teacher learnt from
    rule = dataclasses.replace(base, task=dataclasses.replace(base.task, hold_steps=100))
    assert task_mismatch(base, rule) == ""  # evaluation scores the task's own success rule anyway
    seen = dataclasses.replace(base, task=dataclasses.replace(base.task, obs_position_resolution=0.0))
    assert task_mismatch(base, seen) == "obs_position_resolution"


def _constant(value: float):
    return lambda obs: torch.full((obs.shape[0], 4), value)


def _lengths(policy, seed: int, n: int = 4) -> list[int]:
    """Length of each copy's first episode under ``policy`` (the lengths `label_rollout` must record)."""
    env = make_env("l2fc", num_envs=n, compile=False)
    obs, _ = env.reset(seed=seed)
    length = torch.zeros(n, dtype=torch.long)
    running = torch.ones(n, dtype=torch.bool)
    while bool(running.any()):
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        length += running.long()
        running &= ~(terminated | truncated)
    return length.tolist()


@pytest.mark.parametrize("teacher_flies", [False, True])
def test_every_state_flown_is_labelled_by_its_copys_teacher(teacher_flies):
    student, fall, climb = _constant(-1.0), _constant(-0.2), _constant(2.0)  # climb's label clips to 1
    env = make_env("l2fc", num_envs=4, compile=False)
    assignment = torch.tensor([0, 1, 0, 1])
    obs, labels, taught, success = label_rollout(student, [fall, climb], assignment, env, 7, teacher_flies)
    if teacher_flies:  # copies 0, 2 flown by `fall`, 1, 3 by `climb`
        pairs = zip(_lengths(fall, 7), _lengths(climb, 7), strict=True)
        lengths = [a if k % 2 == 0 else b for k, (a, b) in enumerate(pairs)]
    else:
        lengths = _lengths(student, 7)
    assert obs.shape == (sum(lengths), 38) and labels.shape == (sum(lengths), 4)
    assert int((labels == -0.2).all(1).sum()) == lengths[0] + lengths[2]
    assert int((labels == 1.0).all(1).sum()) == lengths[1] + lengths[3]
    assert torch.equal((labels == 1.0).all(1), taught == 1)  # each row names the teacher that labelled it
    assert not success.any()  # no constant command arrives and holds


def test_first_flights_scores_each_copys_first_episode_only():
    env = make_env("l2fc", num_envs=3, compile=False)
    steps = []
    step = env.step
    env.step = lambda actions: steps.append(1) or step(actions)  # type: ignore[method-assign]
    success = first_flights(_constant(-1.0), env, 3)
    assert success.shape == (3,) and success.dtype == torch.bool and not success.any()
    assert len(steps) == max(_lengths(_constant(-1.0), 3, n=3))  # it stops when the last first episode ends


def test_a_policy_distilled_into_itself_comes_out_unchanged(tmp_path):
    """One teacher that is also the init: every label is the student's own executed action, so the loss
    is 0 up to float rounding (batches of other sizes) and the few Adam steps, each ~lr per weight, leave
    the executed actions where they were."""
    out = tmp_path / "student"
    # seed 34: the model's one flight from there crashes at step 94 (a test of seconds, not minutes)
    args = DistillArgs(
        (str(MODEL),), str(out), rounds=1, spawns=1, seed=34, epochs=1, eval_episodes=1, eval_seed=34
    )
    folder, record = distill(args, progress=False)
    files = {"config.json", "policy.pt", "distill.json", "eval.json"}
    assert folder == out and {p.name for p in out.iterdir()} == files
    assert json.loads((out / "eval.json").read_text())["episodes"] == 1
    (row,) = record["rounds"]
    assert row["fit_loss"] < 1e-5 and row["taught_by"] == [1]
    assert row["flown_success"] == row["teacher_success"][0]  # the teacher flew round 0, as screened
    assert json.loads((out / "distill.json").read_text())["teachers"] == [str(MODEL)]
    _, before, _ = load_policy(MODEL)
    _, after, _ = load_policy(out)
    obs = torch.randn(64, 38)
    change = (before(obs).clamp(-1, 1) - after(obs).clamp(-1, 1)).abs()
    assert float(change.max()) < 0.05


def test_bad_arguments_are_one_line_errors(tmp_path, capsys):
    code = cli_main(["distill", str(MODEL), "--out", str(tmp_path / "s"), "--rounds", "0"])
    assert code == 2 and "--rounds must be >= 1, got 0" in capsys.readouterr().err
    out = str(tmp_path / "s")
    code = cli_main(["distill", str(MODEL), "--out", out, "--rounds", "1", "--teacher-rounds", "2"])
    assert code == 2 and "--teacher-rounds must be <= --rounds (1), got 2" in capsys.readouterr().err
    code = cli_main(["distill", str(tmp_path), "--out", str(tmp_path / "s")])
    assert code == 2 and "not a run folder" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


def test_a_tanh_squashed_student_is_refused(tmp_path):
    """The fit's loss is that of an executed clipped mean, so a student trained with `--net.action-squash
    tanh` is refused before anything is flown or written."""
    import shutil

    folder = tmp_path / "tanh_model"
    shutil.copytree(MODEL, folder)
    config = json.loads((folder / "config.json").read_text())
    config["algo"]["net"]["action_squash"] = "tanh"
    (folder / "config.json").write_text(json.dumps(config))
    args = DistillArgs((str(folder),), str(tmp_path / "student"), rounds=1, spawns=1)
    with pytest.raises(ValueError, match="action-squash clip"):
        distill(args, progress=False)
    assert not (tmp_path / "student").exists()
