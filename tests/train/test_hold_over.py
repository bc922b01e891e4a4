"""The run loop's hold-over for a curiosity module with a lookahead (HCM's complete bonus)."""

from __future__ import annotations

import pytest
import torch

from curiofly.bench.train import ZeroCuriosity
from curiofly.curiosity.base import CuriosityBlock
from curiofly.train.config import OutputConfig, PPOConfig, TrainConfig
from curiofly.train.trainer import Trainer
from tests.train.configs import make_config

T, L, N = 12, 5, 3


def config(**kw) -> TrainConfig:
    base = dict(
        num_envs=N,
        steps_per_env=T,
        total_steps=10_000,
        ppo=PPOConfig(epochs=1, minibatch_size=16),
        env_compile="off",
        output=OutputConfig(tensorboard=False, progress=False, eval_episodes=0),
    )
    base.update(kw)
    return make_config(**base)


class LateCuriosity(ZeroCuriosity):
    """Lookahead L; r_int of output row i is a distinct marker 1000 * call + i, so slicing shows."""

    def __init__(self, lookahead: int = L) -> None:
        self._lookahead = lookahead
        self.blocks: list[CuriosityBlock] = []

    @property
    def lookahead(self) -> int:
        return self._lookahead

    def intrinsic_reward(self, block: CuriosityBlock) -> torch.Tensor:
        self.blocks.append(CuriosityBlock(*(x.clone() for x in block)))
        rows = torch.arange(block.rewards.shape[0], dtype=torch.float32) + 1000 * len(self.blocks)
        return rows[:, None].expand_as(block.rewards).clone()


def test_held_over_steps_train_with_their_late_r_int(fake_env_cls, monkeypatch) -> None:
    cur = LateCuriosity()
    trainer = Trainer(config(), env=fake_env_cls(N, time_limit=7), curiosity=cur)
    seen: list[tuple[torch.Tensor, torch.Tensor]] = []
    held_seen: list[int] = []
    original = trainer._advantages

    def spy(r_int, buf, held=0):
        seen.append((buf.obs.clone(), r_int.clone()))
        held_seen.append(held)
        return original(r_int, buf, held)

    monkeypatch.setattr(trainer, "_advantages", spy)
    assert trainer.new_steps == T + L
    trainer.iterate()
    assert trainer.env_steps == (T + L) * N and trainer.new_steps == T
    trainer.iterate()
    trainer.iterate()
    assert trainer.env_steps == (T + L + 2 * T) * N
    # the module sees consecutive, non-overlapping blocks: T + L new steps, then T
    assert [b.obs.shape[0] for b in cur.blocks] == [T + L, T, T]
    assert held_seen == [0, L, L]  # the first L steps of the later batches were sampled one update earlier
    stream = torch.cat([b.obs for b in cur.blocks])  # every step taken, in order
    for k, (obs, r_int) in enumerate(seen):
        # update k trains on steps kT ... kT + T - 1 of the stream: the windows follow one another
        assert torch.equal(obs, stream[k * T : (k + 1) * T])
        # ... with the last T rows of the module's answer (the first call's answer starts L early)
        late = cur.blocks[k].obs.shape[0] - T
        assert torch.equal(r_int[:, 0], torch.arange(T, dtype=torch.float32) + late + 1000 * (k + 1))


def test_plain_ppo_holds_nothing_over(fake_env_cls) -> None:
    trainer = Trainer(config(), env=fake_env_cls(N))
    assert trainer.lookahead == 0 and trainer.buffer.num_steps == T
    trainer.iterate()
    assert trainer.env_steps == T * N and trainer.new_steps == T


def test_lookahead_must_be_shorter_than_the_rollout(fake_env_cls) -> None:
    with pytest.raises(ValueError, match="steps_per_env"):
        Trainer(config(), env=fake_env_cls(N), curiosity=LateCuriosity(lookahead=T))


def test_horizon_reset_cannot_cut_through_held_over_steps(fake_env_cls) -> None:
    with pytest.raises(ValueError, match="horizon_reset"):
        Trainer(config(horizon_reset=True), env=fake_env_cls(N), curiosity=LateCuriosity())
