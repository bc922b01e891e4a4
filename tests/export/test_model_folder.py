"""A model folder holds the policy only and acts exactly as the run folder it came from."""

from __future__ import annotations

import pytest
import torch

from curiofly.cli import main as cli
from curiofly.export.model_folder import MODEL_FILE
from curiofly.train.evaluate import load_policy


@pytest.fixture()
def ppo_run(tiny_l2fc_run):
    """The shared tiny L2FC PPO run folder (with its own end-of-training evaluation); read only here."""
    return tiny_l2fc_run


def test_the_model_folder_has_no_training_state_and_the_same_actions(ppo_run, tmp_path) -> None:
    out = tmp_path / "model"
    assert cli(["export", str(ppo_run), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "eval.json", MODEL_FILE]
    state = torch.load(out / MODEL_FILE, weights_only=False)
    assert state["policy_only"] and "optimizers" not in state and "rng" not in state
    assert not any(k.startswith("value") for k in state["model"])
    _, run_policy, _ = load_policy(ppo_run)
    _, model_policy, _ = load_policy(out)
    obs = torch.randn(64, 38) * 3
    assert torch.equal(run_policy(obs), model_policy(obs))


def test_eval_takes_a_model_folder(ppo_run, tmp_path, capsys) -> None:
    out = tmp_path / "model"
    assert cli(["export", str(ppo_run), "--out", str(out)]) == 0
    assert cli(["eval", str(out), "--episodes", "2", "--json"]) == 0
    assert '"success_rate"' in capsys.readouterr().out


def test_export_replaces_an_existing_model_folder_whole(ppo_run, tmp_path) -> None:
    out = tmp_path / "model"
    out.mkdir()
    (out / "stale.txt").write_text("from an earlier export")
    assert cli(["export", str(ppo_run), "--out", str(out)]) == 0
    assert not (out / "stale.txt").exists() and (out / MODEL_FILE).exists()
    assert not any(p.name.endswith((".tmp", ".old")) for p in tmp_path.iterdir())


def test_a_folder_that_is_not_a_run_exits_2_with_one_line(tmp_path, capsys) -> None:
    assert cli(["export", str(tmp_path / "nothing"), "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("curiofly export:") and "\n" not in err


def test_a_model_folder_whose_weights_do_not_fit_its_config_is_refused(ppo_run, tmp_path) -> None:
    out = tmp_path / "model"
    assert cli(["export", str(ppo_run), "--out", str(out)]) == 0
    state = torch.load(out / MODEL_FILE, weights_only=False)
    state["model"]["policy.extra.weight"] = torch.zeros(1)
    torch.save(state, out / MODEL_FILE)
    with pytest.raises(ValueError, match="do not match its config"):
        load_policy(out)


def test_the_readme_snippet_flies_a_model_folder_in_the_gymnasium_env(ppo_run, tmp_path) -> None:
    import gymnasium

    from curiofly.train.evaluate import load_numpy_policy

    out = tmp_path / "model"
    assert cli(["export", str(ppo_run), "--out", str(out)]) == 0
    act = load_numpy_policy(out)
    env = gymnasium.make("curiofly/L2FC-v0", time_limit=50)
    obs, _ = env.reset(seed=0)
    for _ in range(60):
        obs, _, terminated, truncated, info = env.step(act(obs))
        if terminated or truncated:
            break
    assert (terminated or truncated) and "episode" in info


def test_a_state_log_std_run_exports_the_mean_rows_only(tmp_path) -> None:
    """--net.state-log-std: the policy network has 2A outputs; its model folder keeps them, the
    deployable policy (every export format's source) only the mean's A, and both act as the run."""
    from curiofly.export.deployable import load_deployable

    args = "train --algo ppo --task l2fc --total-steps 128 --num-envs 4 --steps-per-env 32 --ppo.epochs 1"
    args += " --env-compile off --l2fc.time-limit 200 --output.eval-episodes 0 --output.no-progress"
    args += " --output.no-tensorboard --net.learn-log-std --net.state-log-std --name state --out"
    assert cli(args.split() + [str(tmp_path)]) == 0
    run, out = tmp_path / "state", tmp_path / "model"
    assert cli(["export", str(run), "--out", str(out)]) == 0
    assert torch.load(out / MODEL_FILE, weights_only=False)["model"]["policy.out.weight"].shape[0] == 8
    _, run_policy, _ = load_policy(run)
    _, model_policy, _ = load_policy(out)
    obs = torch.randn(64, 38) * 3
    assert run_policy(obs).shape == (64, 4) and torch.equal(run_policy(obs), model_policy(obs))
    deployable, _, _ = load_deployable(out)
    assert deployable.act_dim == 4
    with torch.no_grad():
        assert torch.allclose(deployable(obs), run_policy(obs).clamp(-1.0, 1.0), atol=1e-6)
