"""Runs that meet a fault: a NaN or inf in training stops the run naming the iteration and the quantity
and keeps the last good checkpoint; an unreadable checkpoint is named, and ``--resume`` falls back to
the previous good one (on the fake env of `tests.train.conftest`)."""

from __future__ import annotations

import math

import pytest
import torch

from curiofly.algos.agent import NonFiniteError
from curiofly.algos.ppo import PPO
from curiofly.algos.ppo_config import PPOConfig
from curiofly.cli import main as curiofly
from curiofly.config import HoverConfig
from curiofly.nets.actor_critic import ActorCritic
from curiofly.storage.rollout import TrainBatch
from curiofly.train import checkpoint as ckpt
from curiofly.train.config import OutputConfig, PPOAlgo, TrainConfig
from curiofly.train.runner import train

TINY = "--task hover --num-envs 4 --steps-per-env 16 --ppo.epochs 1 --ppo.minibatch-size 32 --env-compile off"
TINY += " --output.eval-episodes 0 --output.no-progress --output.no-tensorboard --output.checkpoint-every 1"


def tiny(tmp_path, iterations: int = 4, **ppo: int) -> TrainConfig:
    return TrainConfig(
        task=HoverConfig(),
        num_envs=4,
        total_steps=64 * iterations,
        out=str(tmp_path),
        name="run",
        algo=PPOAlgo(steps_per_env=16, ppo=PPOConfig(**{"epochs": 1, "minibatch_size": 32, **ppo})),
        env_compile="off",
        update_threads=1,  # (the poisoning below hooks the one-thread update's step and Adam)
        output=OutputConfig(tensorboard=False, progress=False, eval_episodes=0, checkpoint_every=1),
    )


# ------------------------------------------------------------------------------------------ NaN, inf
def _poison_from(monkeypatch, iteration: int, where: str) -> None:
    """From PPO update number ``iteration`` on (1-based), make its last minibatch's ``where``
    non-finite: 'loss' (its statistics, as a NaN loss gives them) or 'parameter' (a policy weight after
    the Adam step). The run's updates have one minibatch each."""
    update, adam_step, calls = PPO.update, PPO._adam_step, [0]

    def counted_update(self: PPO, batch: TrainBatch, generator=None, minibatch_size=None) -> dict[str, float]:
        calls[0] += 1
        if calls[0] >= iteration and where == "loss":
            fused = self.fused
            assert fused is not None
            self.fused = lambda rows: fused(rows) * torch.tensor([math.nan] + [1.0] * 5)  # type: ignore[assignment]
            try:
                return update(self, batch, generator, minibatch_size)
            finally:
                self.fused = fused
        return update(self, batch, generator, minibatch_size)

    def poisoned_step(self: PPO, plan) -> None:
        adam_step(self, plan)
        if calls[0] >= iteration and where == "parameter":
            with torch.no_grad():
                self.model.policy.out.weight[0, 0] = math.inf

    monkeypatch.setattr(PPO, "update", counted_update)
    monkeypatch.setattr(PPO, "_adam_step", poisoned_step)


@pytest.mark.parametrize(
    ("where", "message"),
    [("loss", "iteration 3: policy loss is nan"), ("parameter", "iteration 3: parameter policy.out.weight")],
)
def test_a_non_finite_update_stops_the_run_and_keeps_the_last_good_checkpoint(
    tmp_path, patch_build_env, monkeypatch, where, message
) -> None:
    _poison_from(monkeypatch, 3, where)
    with pytest.raises(NonFiniteError, match=message) as caught:
        train(tiny(tmp_path, minibatch_size=64), echo=False)
    run = tmp_path / "run"
    assert caught.value.iteration == 3
    assert caught.value.last_good == run / "checkpoints" / "ckpt_0000002.pt"
    assert "ckpt_0000002.pt" in str(caught.value)
    assert [p.name for p in ckpt.checkpoint_paths(run)] == ["ckpt_0000001.pt", "ckpt_0000002.pt"]
    good = ckpt.load_checkpoint(run)["model"]
    assert all(bool(torch.isfinite(t).all()) for t in good.values())


def test_a_diverging_run_on_the_command_line_exits_1_with_one_line(tmp_path, patch_build_env, capsys) -> None:
    """A learning rate no Adam survives: the first update's parameters overflow."""
    argv = ["train", *TINY.split(), "--ppo.lr", "1e38", "--ppo.grad-clip", "none", "--out", str(tmp_path)]
    assert curiofly(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0]
    assert err[0].startswith("curiofly train: error: iteration ") and " is " in err[0]


def test_non_finite_observations_and_rewards_are_named(tmp_path, monkeypatch, fake_env_cls) -> None:
    class NaNRewardEnv(fake_env_cls):
        def step(self, actions):
            obs, reward, terminated, truncated, info = super().step(actions)
            if self.steps_taken > 4 * 20:  # in the second rollout
                reward = reward.clone()
                reward[1] = math.inf
            return obs, reward, terminated, truncated, info

    with pytest.raises(NonFiniteError, match="iteration 2: the env's reward during the rollout is inf"):
        train(tiny(tmp_path), env=NaNRewardEnv(4), echo=False)


def test_the_finiteness_check_adds_no_host_sync_per_minibatch(monkeypatch) -> None:
    """Host syncs (item, tolist, bool, float of a tensor) per update do not grow with the minibatches."""
    syncs = [0]
    for name in ("item", "tolist", "__bool__", "__float__"):
        original = getattr(torch.Tensor, name)

        def counted(self, *args, _original=original):
            syncs[0] += 1
            return _original(self, *args)

        monkeypatch.setattr(torch.Tensor, name, counted)
    gen = torch.Generator().manual_seed(0)
    b = 256
    batch = TrainBatch(
        torch.randn(b, 38, generator=gen), torch.randn(b, 4, generator=gen), torch.randn(b, generator=gen),
        torch.randn(b, generator=gen), torch.randn(b, 1, generator=gen), torch.randn(b, 1, generator=gen),
    )  # fmt: skip
    counts = []
    for epochs in (1, 8):
        ppo = PPO(ActorCritic(num_value_heads=1), PPOConfig(epochs=epochs, minibatch_size=32))
        ppo.update(batch, gen)  # the first update builds the Adam states
        syncs[0] = 0
        out = ppo.update(batch, gen)
        counts.append(syncs[0])
        assert out["ppo/minibatches"] == 8 * epochs
    assert counts[0] == counts[1]


# ----------------------------------------------------------------------------- unreadable checkpoints
@pytest.fixture
def run3(tmp_path, patch_build_env):
    """A finished three-iteration run (checkpoints 1, 2, 3)."""
    train(tiny(tmp_path, iterations=3), echo=False)
    return tmp_path / "run"


def _truncate(path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def test_a_truncated_checkpoint_is_named(run3) -> None:
    newest = ckpt.latest_checkpoint(run3)
    _truncate(newest)
    with pytest.raises(ValueError, match=f"checkpoint {newest} is unreadable"):
        ckpt.load_checkpoint(newest)
    with pytest.raises(ValueError, match="ckpt_0000003.pt is unreadable"):
        ckpt.load_checkpoint(run3)  # a run folder: its newest


def test_eval_of_a_run_whose_checkpoint_is_garbage_exits_2_naming_it(run3, capsys) -> None:
    ckpt.latest_checkpoint(run3).write_bytes(b"not a checkpoint at all")
    assert curiofly(["eval", str(run3), "--episodes", "4"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ckpt_0000003.pt is unreadable" in err[0]


def test_eval_of_an_unfinished_run_says_which_checkpoint_it_scored(run3, capsys) -> None:
    assert curiofly(["eval", str(run3), "--episodes", "4"]) == 0
    assert "has not finished" not in capsys.readouterr().err  # a finished run: no note
    (run3 / "summary.txt").unlink()  # as a run still training, or killed before its end
    assert curiofly(["eval", str(run3), "--episodes", "4"]) == 0
    err = capsys.readouterr().err
    assert f"{run3} has not finished training" in err and f"checkpoint at {3 * 64:,} env steps" in err


def test_resume_falls_back_to_the_previous_good_checkpoint_and_says_so(run3, capsys) -> None:
    _truncate(ckpt.latest_checkpoint(run3))
    capsys.readouterr()
    assert curiofly(["train", "--resume", str(run3), "--total-steps", str(64 * 4)]) == 0
    err = capsys.readouterr().err
    assert "ckpt_0000003.pt is unreadable" in err
    assert "resuming from the previous good checkpoint" in err and "ckpt_0000002.pt" in err
    assert ckpt.load_checkpoint(run3)["counters"]["iteration"] == 4
    assert ckpt.load_checkpoint(run3 / "checkpoints" / "ckpt_0000003.pt")["counters"]["iteration"] == 3


def test_resume_with_no_readable_checkpoint_names_every_file(run3, capsys) -> None:
    for path in ckpt.checkpoint_paths(run3):
        _truncate(path)
    assert curiofly(["train", "--resume", str(run3)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert all(f"ckpt_000000{i}.pt is unreadable" in err[0] for i in (1, 2, 3))


def test_a_run_keeps_at_least_two_checkpoints() -> None:
    with pytest.raises(ValueError, match="keep_checkpoints"):
        OutputConfig(keep_checkpoints=1)
