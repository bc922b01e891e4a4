"""What the trainer hands GAE and PPO, against an independent computation from what the env returned.

A scripted env ends episodes at known steps, by crash/success (terminated) and by the time limit
(truncated), and records every observation, final observation and reward it gave out. A stub curiosity
module returns a known r_int. The value targets and advantages of the trainer's batch must then equal a
plain loop over SPEC §5: per-head GAE with the bootstrap from V(final obs) at a truncation, no
bootstrap at a termination, r_int in head 1, and the policy advantage from the combined TD error.

Private names used: ``Trainer._advantages`` (the batch of a collected rollout, before the update).
``VALUE_CHUNK_ROWS`` is patched to make the value pass split where it would not at this size.
"""

from __future__ import annotations

import copy

import pytest
import torch

from curiofly.bench.train import ZeroCuriosity
from curiofly.curiosity.base import CuriosityBlock
from curiofly.train import trainer as trainer_module
from curiofly.train.config import OutputConfig, PPOConfig, TrainConfig
from curiofly.train.trainer import Trainer
from tests.train.configs import make_config

T, N = 12, 2
GAMMA, LAM = 0.9, 0.8
ENDS = {  # (step, copy) -> how the episode ends there
    (3, 0): "truncated",
    (7, 0): "terminated",
    (11, 0): "truncated",  # the rollout's last step
    (2, 1): "terminated",
    (8, 1): "truncated",
}


class ScriptedEnv:
    """N copies with random observations and rewards; episodes end as ``ENDS`` says (step t of the
    first rollout; the schedule repeats every T steps). Records what it returned."""

    obs_dim, act_dim = 38, 4

    def __init__(self) -> None:
        self.num_envs = N
        self.device = torch.device("cpu")
        self.dtype = torch.float32
        self.gen = torch.Generator().manual_seed(5)
        self.t = 0
        self.obs_seen: list[torch.Tensor] = []  # obs_seen[t]: the observation the action at t saw
        self.next_seen: list[torch.Tensor] = []  # s_{t+1}: the final observation where an episode ended
        self.rewards: list[torch.Tensor] = []
        self.terminated: list[torch.Tensor] = []
        self.truncated: list[torch.Tensor] = []
        self._obs = torch.zeros(N, 38)

    def _draw(self) -> torch.Tensor:
        return torch.rand(N, 38, generator=self.gen) * 2 - 1

    def reset(self, seed: int | None = None):
        self._obs = self._draw()
        return self._obs.clone(), {}

    def step(self, actions: torch.Tensor):
        step = self.t % T
        kinds = [ENDS.get((step, c)) for c in range(N)]
        terminated = torch.tensor([k == "terminated" for k in kinds])
        truncated = torch.tensor([k == "truncated" for k in kinds])
        done = terminated | truncated
        reward = torch.rand(N, generator=self.gen) * 4 - 2
        final = self._draw()  # the state the step led to
        fresh = self._draw()  # the next episode's first observation
        obs = torch.where(done[:, None], fresh, final)
        self.obs_seen.append(self._obs.clone())
        self.next_seen.append(final.clone())
        self.rewards.append(reward.clone())
        self.terminated.append(terminated.clone())
        self.truncated.append(truncated.clone())
        self._obs = obs
        self.t += 1
        return obs.clone(), reward, terminated, truncated, {"final_obs": final, "episode": {"done": done}}


class KnownCuriosity(ZeroCuriosity):
    """r_int = a fixed random (T, N) tensor, whatever the block."""

    def __init__(self) -> None:
        self.r_int = torch.rand(T, N, generator=torch.Generator().manual_seed(9)) * 3

    def intrinsic_reward(self, block: CuriosityBlock) -> torch.Tensor:
        return self.r_int.clone()


def config(**kw) -> TrainConfig:
    base = dict(
        num_envs=N,
        steps_per_env=T,
        total_steps=N * T * 2,
        ppo=PPOConfig(epochs=1, minibatch_size=8, gamma=GAMMA, gae_lambda=LAM),
        env_compile="off",
        output=OutputConfig(tensorboard=False, progress=False, eval_episodes=0),
    )
    base.update(kw)
    return make_config(**base)


def reference(trainer: Trainer, env: ScriptedEnv, r_int: torch.Tensor | None, first: int = 0, rms=None):
    """Per-head returns (T, N, H) and the policy advantage (T, N), by a plain loop over SPEC §5.

    Values come from the trainer's networks on observations normalised by ``rms`` (default: the
    trainer's normaliser as it is now)."""
    rms = trainer.obs_rms if rms is None else rms
    steps = range(first, first + T)
    obs = torch.stack([env.obs_seen[t] for t in steps])
    nxt = torch.stack([env.next_seen[t] for t in steps])
    with torch.no_grad():
        v = trainer.model.values(rms.normalize(obs.reshape(T * N, 38))).reshape(T, N, -1)
        v_next = trainer.model.values(rms.normalize(nxt.reshape(T * N, 38))).reshape(T, N, -1)
    heads = v.shape[-1]
    rewards = [torch.stack([env.rewards[t] for t in steps])]
    if heads == 2:
        rewards.append(r_int)
    term = torch.stack([env.terminated[t] for t in steps])
    trunc = torch.stack([env.truncated[t] for t in steps])
    returns = torch.zeros(T, N, heads)
    policy = torch.zeros(T, N)
    for c in range(N):
        a_head = [0.0] * heads
        a_sum = 0.0
        for t in reversed(range(T)):
            boot = 0.0 if term[t, c] else 1.0
            carry = 0.0 if (term[t, c] or trunc[t, c]) else 1.0
            delta_sum = 0.0
            for h in range(heads):
                delta = float(rewards[h][t, c]) + GAMMA * boot * float(v_next[t, c, h]) - float(v[t, c, h])
                a_head[h] = delta + GAMMA * LAM * carry * a_head[h]
                returns[t, c, h] = a_head[h] + float(v[t, c, h])
                delta_sum += delta
            a_sum = delta_sum + GAMMA * LAM * carry * a_sum  # the combined TD error, accumulated
            policy[t, c] = a_sum
    return returns, policy, v


@pytest.mark.parametrize("chunk", [None, 5])
def test_batch_bootstraps_truncations_cuts_terminations_and_carries_r_int(chunk, monkeypatch) -> None:
    """Also with the value pass in chunks of 5 rows, which cross the seam between the T x N states
    s_t and the T x N states s_{t+1} evaluated after them (`VALUE_CHUNK_ROWS`)."""
    if chunk is not None:
        monkeypatch.setattr(trainer_module, "VALUE_CHUNK_ROWS", chunk)
    env, curiosity = ScriptedEnv(), KnownCuriosity()
    trainer = Trainer(config(), env=env, curiosity=curiosity)
    trainer.collect()
    r_int = curiosity.intrinsic_reward(trainer.buffer.curiosity_block())
    batch = trainer._advantages(r_int)
    returns, policy, values = reference(trainer, env, r_int)
    torch.testing.assert_close(batch.returns.reshape(T, N, 2), returns)
    torch.testing.assert_close(batch.advantages.reshape(T, N), policy)
    torch.testing.assert_close(batch.values_old.reshape(T, N, 2), values)
    obs = torch.stack(env.obs_seen[:T]).reshape(T * N, 38)
    torch.testing.assert_close(batch.obs, trainer.obs_rms.normalize(obs))


def test_one_head_batch_is_extrinsic_gae() -> None:
    env = ScriptedEnv()
    trainer = Trainer(config(), env=env)
    trainer.collect()
    batch = trainer._advantages(None)
    returns, policy, _ = reference(trainer, env, None)
    torch.testing.assert_close(batch.returns.reshape(T, N, 1), returns)
    torch.testing.assert_close(batch.advantages.reshape(T, N), policy)


def test_a_real_iteration_hands_ppo_the_reference_batch() -> None:
    """Through `Trainer.iterate`: the batch PPO's update receives, in the second iteration too. The
    observations are normalised with the statistics from before the rollout (frozen until the update
    is done), and the normaliser then absorbs the rollout. Today the batch holds the whole rollout,
    T x N rows in order."""
    env, curiosity = ScriptedEnv(), KnownCuriosity()
    trainer = Trainer(config(), env=env, curiosity=curiosity)
    update = trainer.ppo.update
    checked: list[int] = []
    frozen: list = []

    def check_then_update(batch, generator=None, minibatch_size=None):
        first = T * len(checked)
        returns, policy, _ = reference(trainer, env, curiosity.r_int, first=first, rms=frozen[-1])
        torch.testing.assert_close(batch.returns.reshape(T, N, 2), returns)
        torch.testing.assert_close(batch.advantages.reshape(T, N), policy)
        obs = torch.stack(env.obs_seen[first : first + T]).reshape(T * N, 38)
        torch.testing.assert_close(batch.obs, frozen[-1].normalize(obs))
        checked.append(first)
        return update(batch, generator, minibatch_size)

    trainer.ppo.update = check_then_update  # type: ignore[method-assign]
    for k in range(2):
        frozen.append(copy.deepcopy(trainer.obs_rms))
        trainer.iterate()
        seen = torch.stack(env.obs_seen[: T * (k + 1)]).reshape(-1, 38)
        torch.testing.assert_close(trainer.obs_rms.mean.float(), seen.mean(0), rtol=1e-3, atol=1e-5)
    assert checked == [0, T]


@pytest.mark.parametrize(("heads", "anneal"), [(1, True), (2, True), (2, False)])
def test_learning_rates_anneal_linearly_per_iteration(heads: int, anneal: bool) -> None:
    """With anneal_lr, iteration k (0-based) of K updates with lr x (1 - k / K), each optimiser from
    its own configured rate; without it the rates stay put."""
    ppo = PPOConfig(epochs=1, minibatch_size=8, lr=4e-3, lr_int=2e-3, anneal_lr=anneal)
    seen = _learning_rates(ppo, heads, iterations=4)
    expected = [[lr * (1 - k / 4 if anneal else 1) for lr in (4e-3, 2e-3)[:heads]] for k in range(4)]
    assert seen == [pytest.approx(e) for e in expected]


def test_learning_rates_hold_until_anneal_lr_from_then_decay_to_zero() -> None:
    """anneal_lr_from = 0.5 of K = 8 updates: iterations 0-4 at the full rates, then (1 - k / K) / 0.5,
    i.e. 0.75, 0.5, 0.25 of them: the decay reaches 0 at the run's end as the plain schedule does."""
    ppo = PPOConfig(epochs=1, minibatch_size=8, lr=4e-3, lr_int=2e-3, anneal_lr=True, anneal_lr_from=0.5)
    seen = _learning_rates(ppo, heads=2, iterations=8)
    fractions = [1, 1, 1, 1, 1, 0.75, 0.5, 0.25]
    assert seen == [pytest.approx([4e-3 * f, 2e-3 * f]) for f in fractions]


def test_anneal_lr_from_without_anneal_lr_is_refused() -> None:
    with pytest.raises(ValueError, match="anneal_lr_from > 0 needs anneal_lr"):
        PPOConfig(anneal_lr_from=0.5)
    with pytest.raises(ValueError, match="anneal_lr_from"):
        PPOConfig(anneal_lr=True, anneal_lr_from=1.0)


@pytest.mark.parametrize("update_threads", [1, 2])
def test_minibatch_size_switches_at_late_minibatch_from_step(update_threads: int) -> None:
    """Updates of N x T = 24 samples, 2 epochs, the switch at env step 96: updates 0-3 (rollouts from
    steps 0-72) take minibatches of 8 (3 per epoch), updates 4-7 one of 24 per epoch, on one or two
    update threads."""
    ppo = PPOConfig(epochs=2, minibatch_size=8, late_minibatch_size=24, late_minibatch_from_step=96)
    trainer = Trainer(
        config(ppo=ppo, total_steps=N * T * 8, update_threads=update_threads),
        env=ScriptedEnv(),
        curiosity=KnownCuriosity(),
    )
    counts = [trainer.iterate()["ppo/minibatches"] for _ in range(8)]
    assert counts == [6.0] * 4 + [2.0] * 4


def test_late_minibatch_from_step_without_late_minibatch_size_is_refused() -> None:
    with pytest.raises(ValueError, match="late_minibatch_from_step > 0 needs late_minibatch_size"):
        PPOConfig(late_minibatch_from_step=16_000_000)
    with pytest.raises(ValueError, match="late_minibatch_from_step"):
        PPOConfig(late_minibatch_size=2048, late_minibatch_from_step=-1)


def _learning_rates(ppo: PPOConfig, heads: int, iterations: int) -> list[list[float]]:
    """Each iteration's learning rates of a Trainer whose run is ``iterations`` updates long."""
    trainer = Trainer(
        config(ppo=ppo, total_steps=N * T * iterations),
        env=ScriptedEnv(),
        curiosity=KnownCuriosity() if heads == 2 else None,
    )
    seen = []
    for _ in range(iterations):
        trainer.iterate()
        seen.append([opt.param_groups[0]["lr"] for opt in trainer.ppo.optimizers])
    return seen


@pytest.mark.parametrize("held", [0, 5, T + 3])
def test_proximal_clip_takes_the_held_over_steps_ratio_from_the_present_policy(held: int) -> None:
    """`PPOConfig.proximal_clip`: the first ``held`` steps per copy (sampled before the last update)
    get the present policy's log-probability as logp_old and the weight π_prox / π_behaviour; the
    other steps keep the behaviour policy's log-probability and weight 1. ``held`` beyond T covers
    the whole batch. Without the flag the batch carries no weights."""
    env, curiosity = ScriptedEnv(), KnownCuriosity()
    trainer = Trainer(config(ppo=PPOConfig(epochs=1, minibatch_size=8, proximal_clip=True)), env=env,
                      curiosity=curiosity)  # fmt: skip
    trainer.collect()
    with torch.no_grad():  # an update in between: the policy that sampled the steps is no longer current
        for p in trainer.model.policy.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=torch.Generator().manual_seed(3)))
    behaviour = trainer.buffer.rows(0, T).logp.reshape(T * N)
    batch = trainer._advantages(curiosity.r_int, held=held)
    rows = min(held, T) * N
    with torch.no_grad():
        mean, log_std = trainer.model.mean_and_log_std(batch.obs)
        present = trainer.model.log_prob(mean, batch.actions, log_std)
    assert not torch.allclose(present, behaviour, atol=1e-3)  # the perturbation moved the policy
    if held == 0:
        assert batch.weights is None and torch.equal(batch.logp_old, behaviour)
        return
    assert batch.weights is not None
    torch.testing.assert_close(batch.logp_old[:rows], present[:rows])
    torch.testing.assert_close(batch.weights[:rows], torch.exp(present[:rows] - behaviour[:rows]))
    assert torch.equal(batch.logp_old[rows:], behaviour[rows:])
    assert torch.equal(batch.weights[rows:], torch.ones(T * N - rows))
    off = Trainer(config(), env=ScriptedEnv(), curiosity=KnownCuriosity())
    off.collect()
    assert off._advantages(curiosity.r_int, held=held).weights is None
