"""The run loop's outputs, checkpoints and resume, and the train / eval command lines (on the fake env)."""

import csv
import json
import os
import signal

import pytest
import torch

from curiofly.config import HoverConfig
from curiofly.train import checkpoint as ckpt
from curiofly.train.config import (
    OutputConfig,
    PPOAlgo,
    PPOConfig,
    TrainConfig,
    config_from_dict,
    config_to_dict,
)
from curiofly.train.logger import read_metrics
from curiofly.train.runner import train
from curiofly.train.trainer import Trainer


def tiny(tmp_path, curiosity=None, **kw) -> TrainConfig:
    base = dict(
        task=HoverConfig(),
        num_envs=4,
        total_steps=64 * 3,
        out=str(tmp_path),
        name="run",
        algo=PPOAlgo(curiosity, steps_per_env=16, ppo=PPOConfig(epochs=1, minibatch_size=32)),
        env_compile="off",
        output=OutputConfig(
            tensorboard=False, progress=False, eval_episodes=4, checkpoint_every=2, visitation_every=2
        ),
    )
    base.update(kw)
    return TrainConfig(**base)


def test_config_round_trips_through_json():
    cfg = TrainConfig(task=HoverConfig(), algo=PPOAlgo(ppo=PPOConfig(lr=1e-3, grad_clip="global")))
    again = config_from_dict(TrainConfig, json.loads(json.dumps(config_to_dict(cfg))))
    assert again == cfg


def test_train_writes_the_run_folder(tmp_path, patch_build_env):
    result = train(
        tiny(
            tmp_path,
            output=OutputConfig(progress=False, eval_episodes=4, checkpoint_every=2, visitation_every=2),
        ),
        echo=False,
    )
    run = result.run_dir
    assert config_from_dict(TrainConfig, json.loads((run / "config.json").read_text())).num_envs == 4
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
    assert {"episode/return", "episode/failed_fly", "loss/value", "ppo/approx_kl", "reward/r_pos"} <= set(
        rows[0]
    )
    assert len(read_metrics(run)) == 3
    assert sorted(p.name for p in (run / "visitation").iterdir()) == [
        "visit_0000002.npz",
        "visit_0000003.npz",
    ]
    assert [p.name for p in ckpt.checkpoint_paths(run)] == ["ckpt_0000002.pt", "ckpt_0000003.pt"]
    assert any((run / "tb").iterdir())
    assert (run / "eval" / "eval_0000003.json").exists() and (
        run / "eval" / "trajectories_0000003.npz"
    ).exists()
    assert result.eval_summary["episodes"] == 4
    assert "evaluation" in (run / "summary.txt").read_text()
    assert not list((run / "checkpoints").glob("*.tmp"))


def test_checkpoint_round_trip_gives_identical_actions(tmp_path, fake_env_cls):
    cfg = tiny(tmp_path)
    a = Trainer(cfg, env=fake_env_cls(4))
    a.iterate()
    a.iterate()
    path = ckpt.save_checkpoint(tmp_path, a.iteration, a.state_dict())
    b = Trainer(TrainConfig(**{**cfg.__dict__, "seed": 7}), env=fake_env_cls(4))
    b.load_state_dict(ckpt.load_checkpoint(path))
    obs = torch.randn(16, 38) * 3
    assert torch.equal(a.act(obs), b.act(obs))
    mean = a.model.action_mean(a.obs_rms.normalize(obs))
    sa, _ = a.model.sample(mean, a.generator)
    sb, _ = b.model.sample(mean, b.generator)
    assert torch.equal(sa, sb)  # the action-noise stream continues identically
    assert b.iteration == 2 and b.env_steps == a.env_steps
    for sa_, sb_ in zip(a.ppo.optimizers, b.ppo.optimizers, strict=True):
        assert torch.equal(sa_.state_dict()["state"][0]["exp_avg"], sb_.state_dict()["state"][0]["exp_avg"])


def test_keep_prunes_old_checkpoints(tmp_path):
    for it in range(1, 6):
        ckpt.save_checkpoint(tmp_path, it, {"x": it}, keep=2)
    assert [p.name for p in ckpt.checkpoint_paths(tmp_path)] == ["ckpt_0000004.pt", "ckpt_0000005.pt"]
    assert ckpt.load_checkpoint(tmp_path)["x"] == 5


def test_resume_continues_from_the_last_checkpoint(tmp_path, patch_build_env):
    cfg = tiny(
        tmp_path, output=OutputConfig(tensorboard=False, progress=False, eval_episodes=0, checkpoint_every=2)
    )
    first = train(cfg, echo=False)
    assert first.agent.iteration == 3
    resumed = train(
        TrainConfig(**{**cfg.__dict__, "resume": str(first.run_dir), "total_steps": 64 * 5}), echo=False
    )
    assert resumed.agent.iteration == 5 and resumed.agent.env_steps == 64 * 5
    assert [r["iteration"] for r in read_metrics(first.run_dir)] == [1, 2, 3, 4, 5]


def test_cli_train_then_eval(tmp_path, patch_build_env, capsys):
    from curiofly.cli import main

    args = "train --algo ppo --task hover --seed 3 --total-steps 128 --num-envs 4 --steps-per-env 16"
    args += " --ppo.epochs 1 --output.eval-episodes 4 --output.no-progress --name cli --out"
    rc = main(args.split() + [str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "evaluation" in out and str(tmp_path / "cli") in out
    rc = main(["eval", str(tmp_path / "cli"), "--episodes", "6", "--json"])
    assert rc == 0
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last["episodes"] == 6
    assert {"success_rate", "crash_rate", "obstacle_hit_rate", "mean_return"} <= set(last)
    cfg = json.loads((tmp_path / "cli" / "config.json").read_text())
    assert cfg["seed"] == 3 and cfg["preset"] == "hover-demo"
    evals = sorted(p.name for p in (tmp_path / "cli" / "eval").glob("eval_*.json"))
    assert evals == ["eval_0000002-6ep-seed1000006.json", "eval_0000002.json"]  # the training's one is kept


def test_cli_refuses_to_overwrite_a_run(tmp_path, patch_build_env, capsys):
    from curiofly.train.cli import main

    args = "--task hover --total-steps 64 --num-envs 4 --steps-per-env 16 --name x --output.eval-episodes 0"
    args = args.split() + ["--output.no-progress", "--out", str(tmp_path)]
    assert main(args) == 0
    assert main(args) == 2
    assert "--resume" in capsys.readouterr().err


def test_cli_train_then_eval_on_the_real_env(tmp_path, capsys):
    from curiofly.cli import main

    args = "train --algo ppo --task hover --total-steps 128 --num-envs 4 --steps-per-env 16 --ppo.epochs 1"
    args += " --env-compile off --hover.time-limit 200 --output.eval-episodes 2 --output.no-progress"
    args += " --output.no-tensorboard --name real --out"
    assert main(args.split() + [str(tmp_path)]) == 0
    flights = tmp_path / "real" / "figures" / "flights.png"  # the final evaluation's flights, figure 5
    assert flights.stat().st_size > 10_000 and flights.with_suffix(".pdf").exists()
    assert str(flights) in capsys.readouterr().out  # the summary says where it is
    assert main(["eval", str(tmp_path / "real"), "--episodes", "3", "--json"]) == 0
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last["episodes"] == 3 and 0.0 <= last["success_rate"] <= 1.0


def test_interrupt_writes_a_checkpoint_to_resume_from(tmp_path, patch_build_env, monkeypatch):
    cfg = tiny(tmp_path, total_steps=64 * 6)
    original = Trainer.iterate

    def iterate(self, on_steps=None):
        if self.iteration == 4:
            raise KeyboardInterrupt
        return original(self, on_steps)

    monkeypatch.setattr(Trainer, "iterate", iterate)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, echo=False)
    run = tmp_path / "run"
    assert ckpt.latest_checkpoint(run).name == "ckpt_0000004.pt"
    monkeypatch.setattr(Trainer, "iterate", original)
    done = train(TrainConfig(**{**cfg.__dict__, "resume": str(run)}), echo=False)
    assert done.agent.iteration == 6 and [r["iteration"] for r in read_metrics(run)] == [1, 2, 3, 4, 5, 6]


def test_smoke_overview_figure_of_a_run_folder(tmp_path) -> None:
    """Smoke test: the end-of-run figure draws from metrics.csv and the last visitation grid without
    error, into figures/overview.png (its content is not checked)."""
    import csv

    import numpy as np

    from curiofly.viz.run_figure import plot_run_overview

    keys = ["iteration", "env_steps", "episode/return", "episode/success", "episode/failed_fly",
            "episode/obstacle_hit", "episode/dist_goal"]  # fmt: skip
    with (tmp_path / "metrics.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, keys)
        writer.writeheader()
        writer.writerows({k: i for k in keys} for i in range(1, 4))
    (tmp_path / "visitation").mkdir()
    counts = np.zeros((200, 200))
    np.savez(tmp_path / "visitation" / "visit_0000003.npz", counts=counts, first_iteration=1,
             last_iteration=3, env_steps=10, half_width=10.0, cell=0.1)  # fmt: skip
    path = plot_run_overview(tmp_path)
    assert path == tmp_path / "figures" / "overview.png" and path.stat().st_size > 1000


def test_sigterm_stops_after_the_iteration_with_a_checkpoint(tmp_path, patch_build_env, monkeypatch):
    cfg = tiny(tmp_path, total_steps=64 * 6)
    original = Trainer.iterate

    def iterate(self, on_steps=None):
        if self.iteration == 2:
            os.kill(os.getpid(), signal.SIGTERM)  # arrives mid-iteration: the iteration still finishes
        return original(self, on_steps)

    monkeypatch.setattr(Trainer, "iterate", iterate)
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, echo=False)
    assert ckpt.latest_checkpoint(tmp_path / "run").name == "ckpt_0000003.pt"
    assert signal.getsignal(signal.SIGTERM) is before


def test_ppo_hcm_run_checkpoints_the_module_and_resumes(tmp_path, patch_build_env):
    """`--algo ppo-hcm` end to end: r_int logged, HCM state in the checkpoint, resume restores it."""
    from curiofly.curiosity import HCMConfig

    hcm = HCMConfig(segment_length=4, ensemble_size=2, hidden=16, batch_size=8, train_steps=2,
                    cross_episodes=True, compute_dtype="float32")  # fmt: skip
    cfg = tiny(tmp_path, curiosity=hcm, total_steps=64 * 4)
    first = train(cfg, echo=False)
    rows = list(csv.DictReader(open(first.run_dir / "metrics.csv")))
    assert float(rows[-1]["reward/int"]) > 0 and float(rows[-1]["curiosity/buffer_segments"]) > 0
    assert rows[0]["ppo/explained_var_int"] != ""
    saved = ckpt.load_checkpoint(ckpt.latest_checkpoint(first.run_dir))["curiosity"]
    assert saved["kind"] == "hcm" and saved["updates_trained"] == 2  # updates 0 and 2 of 4 (train_every 2)

    more = TrainConfig(**{**cfg.__dict__, "resume": str(first.run_dir), "total_steps": 64 * 6})
    resumed = train(more, echo=False)
    module = resumed.agent.curiosity
    assert resumed.agent.iteration == 6 and module.updates_trained == 3  # and update 4 after resuming
    assert len(module.buffer) > saved["buffer"]["count"]


def test_wall_clock_budget_stops_the_run_early_and_still_evaluates(tmp_path, patch_build_env):
    cfg = tiny(tmp_path, max_wall_s=1e-9, total_steps=64 * 50)
    result = train(cfg, echo=False)
    assert result.agent.iteration == 1  # the first iteration already spends the budget
    assert result.eval_summary is not None
    with pytest.raises(ValueError, match="max_wall_s"):
        tiny(tmp_path, max_wall_s=-1.0)


def test_the_run_loop_holds_its_evaluation_code_from_the_start() -> None:
    """A run evaluates at its end; importing that code then would pick up a checkout edited meanwhile
    (a run crashed so in its final evaluation, session 35). The run loop imports it with itself."""
    import subprocess
    import sys

    code = "import sys, curiofly.train.runner; print('curiofly.train.evaluate' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"
