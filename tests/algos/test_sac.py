"""The SAC baseline: SB3's SAC through the VecEnv adapter, in curiofly's run format (SPEC §8).

One small SAC run (4 copies of Hover, 2048 env steps, small networks) is shared by the tests; the
resume test continues a copy of it.
"""

import csv
import json
import shutil

import numpy as np
import pytest
import torch

from curiofly.algos.sac import PPO_ONLY_COLUMNS, SACConfig
from curiofly.algos.sb3_vec_env import SB3VecEnv
from curiofly.config import HoverConfig
from curiofly.envs import make_env
from curiofly.runtime import episode_seed
from curiofly.train import evaluate
from curiofly.train.checkpoint import checkpoint_paths, load_checkpoint
from curiofly.train.cli import main as train_cli
from curiofly.train.cli import parse_config
from curiofly.train.config import OutputConfig, PPOAlgo, PPOConfig, SACAlgo, TrainConfig
from curiofly.train.logger import read_metrics
from curiofly.train.presets import PRESETS, TASK_DEFAULT_PRESET, preset_config
from curiofly.train.runner import train


def main(argv):
    """``curiofly train --algo sac ...`` (a resume takes the algorithm from the run)."""
    return train_cli(argv if "--resume" in argv else ["--algo", "sac", *argv])


SMOKE_FLAGS = [
    "--task", "hover",
    "--num-envs", "4",
    "--total-steps", "2048",
    "--window-steps", "512",
    "--env-compile", "off",
    "--threads", "1",
    "--sac.batch-size", "64",
    "--sac.net-arch", "64", "64",
    "--sac.buffer-size", "10000",
    "--output.checkpoint-every", "2",
    "--output.visitation-every", "2",
    "--output.eval-episodes", "4",
    "--output.no-progress",
]  # fmt: skip


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory):
    """A finished SAC smoke run, through ``curiofly train --algo sac``."""
    out = tmp_path_factory.mktemp("sac")
    threads = torch.get_num_threads()
    try:
        assert train_cli(["--algo", "sac", *SMOKE_FLAGS, "--out", str(out), "--name", "run"]) == 0
    finally:
        torch.set_num_threads(threads)
    return out / "run"


def header(run) -> list[str]:
    with open(run / "metrics.csv") as f:
        return next(csv.reader(f))


def test_smoke_run_writes_the_ppo_run_folder(sac_run):
    cfg = json.loads((sac_run / "config.json").read_text())
    assert cfg["algo"]["kind"] == "sac" and cfg["task"]["kind"] == "hover"
    assert cfg["algo"]["sac"]["batch_size"] == 64
    rows = read_metrics(sac_run)
    assert [(r["iteration"], r["env_steps"]) for r in rows] == [(i, 512 * i) for i in range(1, 5)]
    assert all(r["episode/count"] > 0 and r["episode/return"] is not None for r in rows)
    assert all(r["loss/critic"] is not None and r["loss/policy"] is None for r in rows)
    assert rows[-1]["sac/replay_size"] == 2048
    assert [p.name for p in checkpoint_paths(sac_run)] == ["ckpt_0000002.pt", "ckpt_0000004.pt"]
    assert sorted(p.name for p in (sac_run / "visitation").iterdir()) == [
        "visit_0000002.npz",
        "visit_0000004.npz",
    ]
    visits = np.load(sac_run / "visitation" / "visit_0000004.npz")
    assert visits["counts"].shape == (200, 200) and 0 < visits["counts"].sum() <= 1024
    assert any((sac_run / "tb").iterdir())
    summary = json.loads((sac_run / "eval" / "eval_0000004.json").read_text())
    assert summary["episodes"] == 4 and summary["train_env_steps"] == 2048
    assert "curiofly train: sac on hover" in (sac_run / "summary.txt").read_text()
    state = load_checkpoint(sac_run)
    assert state["counters"]["env_steps"] == 2048 and len(state["replay_buffer"]["observations"]) == 512


def test_metrics_have_every_ppo_column_in_ppo_order(sac_run, tmp_path):
    cfg = TrainConfig(
        task=HoverConfig(),
        num_envs=4,
        total_steps=64,
        out=str(tmp_path),
        name="ppo",
        env_compile="off",
        algo=PPOAlgo(steps_per_env=16, ppo=PPOConfig(epochs=1, minibatch_size=32)),
        output=OutputConfig(tensorboard=False, progress=False, eval_episodes=0),
    )
    ppo_columns = header(train(cfg, echo=False).run_dir)
    sac_columns = header(sac_run)
    assert sac_columns[: len(ppo_columns)] == ppo_columns
    assert set(PPO_ONLY_COLUMNS) <= set(ppo_columns)
    assert {"loss/actor", "loss/critic", "sac/ent_coef"} <= set(sac_columns[len(ppo_columns) :])


def test_curiofly_eval_json_of_the_run(sac_run, capsys):
    assert evaluate.main([str(sac_run), "--episodes", "4", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["episodes"] == 4 and summary["iteration"] == 4
    # every episode ends one way; a crash has one reason (Hover: no obstacles)
    assert summary["success_rate"] + summary["crash_rate"] + summary["timeout_rate"] == pytest.approx(1.0)
    reasons = sum(
        v for k, v in summary.items() if k.startswith("crash_") and k.endswith("_rate") and k != "crash_rate"
    )
    assert reasons == pytest.approx(summary["crash_rate"]) and summary["obstacle_hit_rate"] == 0.0
    # the same numbers as evaluating the loaded policy directly on the same episodes
    cfg, policy, _ = evaluate.load_policy(sac_run)
    env = make_env("hover", 4, seed=episode_seed(cfg.seed), config=cfg.task, compile=False)
    direct = evaluate.evaluate_policy(policy, env, 4, seed=episode_seed(cfg.seed)).summary
    for key in ("success_rate", "crash_rate", "timeout_rate", "mean_return", "mean_length"):
        assert summary[key] == pytest.approx(direct[key]), key


def test_numpy_policy_is_deterministic_and_matches_the_eval_policy(sac_run):
    act = evaluate.load_numpy_policy(sac_run)
    obs = np.random.default_rng(0).normal(size=(3, 38)).astype(np.float32)
    a = act(obs)
    assert a.shape == (3, 4) and np.all(np.abs(a) <= 1) and np.array_equal(a, act(obs))
    assert act(obs[0]).shape == (4,)
    _, policy, _ = evaluate.load_policy(sac_run)
    np.testing.assert_allclose(policy(torch.from_numpy(obs)).numpy(), a, atol=1e-6)
    env = make_env("hover", num_envs=2, compile=False)
    result = evaluate.evaluate_policy(
        lambda o: torch.from_numpy(act(o.numpy())), env, episodes=2, trajectories=0
    )
    assert result.summary["episodes"] == 2


def test_resume_continues_the_step_count_and_the_replay_buffer(sac_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(sac_run, run)
    before = load_checkpoint(run)["counters"]
    flags = ["--resume", str(run), "--total-steps", "3072", "--output.eval-episodes", "0"]
    assert main(flags) == 0
    rows = read_metrics(run)
    assert [(r["iteration"], r["env_steps"]) for r in rows] == [(i, 512 * i) for i in range(1, 7)]
    assert rows[4]["sac/replay_size"] == 2560  # the 2048 stored transitions came back
    assert rows[4]["sac/n_updates"] == rows[3]["sac/n_updates"] + 128
    after = load_checkpoint(run)["counters"]
    assert after["env_steps"] == 3072 and after["episodes"] > before["episodes"]
    assert after["elapsed_s"] > before["elapsed_s"]
    assert json.loads((run / "config.json").read_text())["total_steps"] == 3072


def test_sigterm_stops_a_sac_run_after_the_window_with_a_checkpoint(tmp_path, monkeypatch):
    """The one run loop's clean stop, for SAC: the window in flight ends, then a checkpoint."""
    import os
    import signal

    from curiofly.algos.sac import SACAgent

    original = SACAgent.iterate

    def iterate(self, on_steps=None):
        if self.iteration == 1:
            os.kill(os.getpid(), signal.SIGTERM)  # arrives mid-window: the window still finishes
        return original(self, on_steps)

    monkeypatch.setattr(SACAgent, "iterate", iterate)
    flags = [*SMOKE_FLAGS, "--out", str(tmp_path), "--name", "run", "--output.eval-episodes", "0"]
    assert main([*flags, "--output.no-tensorboard"]) == 130
    state = load_checkpoint(tmp_path / "run")
    assert state["counters"]["iteration"] == 2 and state["counters"]["env_steps"] == 1024


def test_vec_env_marks_time_limits_apart_from_crashes():
    venv = SB3VecEnv(make_env("hover", num_envs=2, config=HoverConfig(time_limit=5), compile=False))
    venv.seed(3)
    obs = venv.reset()
    for _ in range(5):
        obs, rewards, dones, infos = venv.step(np.zeros((2, 4), np.float32))
    assert dones.all() and obs.dtype == np.float32 and rewards.dtype == np.float32
    assert all(i["TimeLimit.truncated"] and i["terminal_observation"].shape == (38,) for i in infos)
    assert not np.array_equal(infos[0]["terminal_observation"], obs[0])  # obs is the next episode's first
    venv = SB3VecEnv(make_env("hover", num_envs=2, compile=False))
    venv.reset()
    venv.start_window(400)
    ended = []
    for _ in range(400):
        _, _, dones, infos = venv.step(-np.ones((2, 4), np.float32))  # motors at idle: it falls
        ended += [i for i, d in zip(infos, dones, strict=True) if d]
    stats = venv.summarize_window()
    assert ended and not any(i["TimeLimit.truncated"] for i in ended)
    assert stats["episode/failed_fly"] == 1.0 and stats["episode/count"] == len(ended)


def test_cli_base_is_the_env_and_window_of_the_tasks_ppo_preset():
    for task, preset in TASK_DEFAULT_PRESET.items():
        base, ppo = parse_config(["--algo", "sac", "--task", task]), preset_config(preset, "ppo", task)
        assert base.task == ppo.task and base.algo.window_steps == ppo.num_envs * ppo.algo.steps_per_env
        assert base.algo.sac == SACConfig() and base.num_envs == 1 and base.preset == preset
        assert base.sim == ppo.sim and base.vehicle == ppo.vehicle
    assert PRESETS["hover-demo"].task == "hover"


def test_invalid_settings_name_the_field(tmp_path):
    with pytest.raises(ValueError, match="SACConfig.batch_size"):
        SACConfig(batch_size=0)
    with pytest.raises(ValueError, match="SACConfig.ent_coef"):
        SACConfig(ent_coef="lots")
    with pytest.raises(ValueError, match="window_steps"):
        TrainConfig(algo=SACAlgo(window_steps=1000), num_envs=3)
    assert main(["--resume", str(tmp_path / "nothing")]) == 2


def test_interrupt_mid_window_checkpoints_and_resume_finishes_the_window(tmp_path, monkeypatch):
    original = SB3VecEnv.step_wait
    calls = {"n": 0}

    def step_wait(self):
        calls["n"] += 1
        if calls["n"] == 150:  # 596 env steps done: inside the second window
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(SB3VecEnv, "step_wait", step_wait)
    flags = [*SMOKE_FLAGS, "--total-steps", "1024", "--out", str(tmp_path), "--name", "run"]
    assert main([*flags, "--output.no-tensorboard", "--output.eval-episodes", "0"]) == 130
    state = load_checkpoint(tmp_path / "run")
    assert state["counters"]["iteration"] == 1 and state["counters"]["env_steps"] == 596
    monkeypatch.setattr(SB3VecEnv, "step_wait", original)
    assert main(["--resume", str(tmp_path / "run"), "--output.eval-episodes", "0"]) == 0
    rows = read_metrics(tmp_path / "run")
    assert [(r["iteration"], r["env_steps"]) for r in rows] == [(1, 512), (2, 1024)]


def test_wall_clock_budget_ends_the_window_after_the_chunk_that_spends_it(tmp_path):
    # One SB3 chunk is 1,024 env steps here; a window of 4,096 would overshoot a spent budget 4x.
    flags = [*SMOKE_FLAGS, "--window-steps", "4096", "--total-steps", "8192", "--max-wall-s", "1e-9"]
    assert main([*flags, "--output.eval-episodes", "0", "--out", str(tmp_path), "--name", "run"]) == 0
    rows = read_metrics(tmp_path / "run")
    assert [(r["iteration"], r["env_steps"]) for r in rows] == [(1, 1024)]
    assert np.isfinite(rows[0]["reward/ext"])  # the cut window is summarised over the steps taken
    state = load_checkpoint(tmp_path / "run")
    assert state["counters"]["env_steps"] == 1024
