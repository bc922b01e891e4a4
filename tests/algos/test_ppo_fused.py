"""The hand-written backward of `curiofly.algos.ppo_fused` against `ppo_loss` + autograd.

Tolerances on a fixed batch, relative per parameter tensor: float32 matmuls against float32 autograd
1e-5 (the same arithmetic in another order); bfloat16 second-layer matmuls against autograd through the
same bfloat16 forward 1e-2 (measured about 5e-3: the backward's products are rounded to bfloat16 here,
to float32 there); bfloat16 against float32 autograd 5e-2 (measured 2e-2) on a batch of ratios near 1,
as in the first
epoch (with ratios spread across the clip boundary, the rounded forward moves a few of them across it and
the log-std's gradient, a sum with cancellation, then differs by up to 50 %).
"""

import dataclasses
import math

import pytest
import torch

from curiofly.algos.ppo import PPO, ppo_loss
from curiofly.algos.ppo_fused import FusedPPOStep
from curiofly.nets.actor_critic import ActorCritic
from curiofly.storage.rollout import Minibatch, TrainBatch, pack_batch
from curiofly.train.config import PPOConfig


def _model(heads: int, learn: bool, mm: torch.dtype | None, seed: int = 0) -> ActorCritic:
    g = torch.Generator().manual_seed(seed)
    model = ActorCritic(num_value_heads=heads, learn_log_std=learn, generator=g, matmul_dtype=mm)
    with torch.no_grad():  # larger output weights than the init, so that every gradient is non-trivial
        for p in model.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=g))
    return model


def _batch(model: ActorCritic, b: int = 384, seed: int = 1, spread: float = 0.3) -> TrainBatch:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(b, 38, generator=g).clamp(-5, 5)
    actions = torch.randn(b, 4, generator=g)
    with torch.no_grad():
        logp = model.log_prob(model.action_mean(obs), actions)
    heads = model.num_value_heads
    return TrainBatch(
        obs=obs,
        actions=actions,
        logp_old=logp + spread * torch.randn(b, generator=g),  # ratios on both sides of the clip range
        advantages=torch.randn(b, generator=g),
        returns=torch.randn(b, heads, generator=g),
        values_old=torch.zeros(b, heads),
    )


@pytest.mark.parametrize("heads,learn", [(1, False), (2, True)])
@pytest.mark.parametrize(
    "mm,ref_mm,tol,spread",
    [(None, None, 1e-5, 0.3), (torch.bfloat16, torch.bfloat16, 1e-2, 0.3), (torch.bfloat16, None, 5e-2, 0.0)],
)
def test_fused_losses_and_gradients_match_autograd(heads, learn, mm, ref_mm, tol, spread):
    cfg = PPOConfig()
    reference = _model(heads, learn, ref_mm)  # autograd through the modules: the reference
    model = _model(heads, learn, mm)
    batch = _batch(reference, spread=spread)
    mb = Minibatch(batch.obs, batch.actions, batch.logp_old, batch.advantages, batch.returns)
    loss, stats_ref = ppo_loss(reference, mb, cfg)
    loss.backward()
    clip_frac = stats_ref[3].item()
    assert 0.1 < clip_frac < 0.9 or spread == 0.0  # both branches of the clipped surrogate are exercised
    stats = FusedPPOStep(model, mm or torch.float32, cfg.clip_eps, cfg.ent_coef, cfg.vf_coef)(
        pack_batch(batch)
    )
    assert stats.shape == stats_ref.shape
    assert torch.allclose(stats, stats_ref.detach(), rtol=tol, atol=tol * stats_ref.abs().max().item())
    names = [n for n, _ in reference.named_parameters()]
    for name, p, q in zip(names, model.parameters(), reference.parameters(), strict=True):
        rel = ((p.grad - q.grad).norm() / q.grad.norm()).item()
        assert rel < tol, f"{name}: relative gradient error {rel:.2e} > {tol}"


def test_fused_update_follows_the_reference_update():
    cfg = PPOConfig(epochs=2, minibatch_size=96)
    models = [_model(2, True, None) for _ in range(2)]
    batch = _batch(models[0])
    outs = []
    for model, fused in zip(models, (False, True), strict=True):
        ppo = PPO(model, dataclasses.replace(cfg, fused_update=fused))
        assert (ppo.fused is not None) == fused
        outs.append(ppo.update(batch, torch.Generator().manual_seed(3)))
    for p, q in zip(models[0].parameters(), models[1].parameters(), strict=True):
        assert torch.allclose(p, q, rtol=1e-4, atol=1e-6)
    for key, value in outs[0].items():
        assert math.isclose(value, outs[1][key], rel_tol=1e-4, abs_tol=1e-6), key


def test_last_smaller_minibatch_runs():
    model = _model(1, False, None)
    ppo = PPO(model, PPOConfig(epochs=1, minibatch_size=100))
    out = ppo.update(_batch(model, b=250), torch.Generator().manual_seed(0))
    assert out["ppo/minibatches"] == 3.0 and math.isfinite(out["loss/total"])


@pytest.mark.slow
def test_compiled_step_matches_eager():
    cfg = PPOConfig(epochs=2, minibatch_size=96)
    models = [_model(2, True, None) for _ in range(2)]
    batch = _batch(models[0])
    for model, compiled in zip(models, (False, True), strict=True):
        PPO(model, dataclasses.replace(cfg, compile_update=compiled)).update(
            batch, torch.Generator().manual_seed(3)
        )
    for p, q in zip(models[0].parameters(), models[1].parameters(), strict=True):
        assert torch.allclose(p, q, rtol=1e-5, atol=1e-7)
