"""The hand-written backward of `curiofly.algos.ppo_fused` against `ppo_loss` + autograd.

Tolerances on a fixed batch, relative per parameter tensor (and on the statistics):

- float32 fused against float32 autograd: 1e-5 (the same arithmetic in another order).
- bfloat16 fused (`fused_loss_and_grads_lowp`, with and without oneDNN's fused tanh) against autograd
  through the same bfloat16 forward (the modules' forward rewritten to round where the fast path rounds:
  bf16 inputs, weights and biases of both hidden layers, h1 rounded to bf16, float32 h2 and output
  layers): 1e-2 (measured <= 5e-3 without oneDNN's tanh, where the forwards agree bit for bit; with it,
  whose tanh differs from torch's by up to one bfloat16 ulp, <= 8e-3), on a batch whose ratios lie on
  both sides of the clip range but none near its boundary (where a 1-ulp change of the forward moves a
  sample across it: with ratios spread through it, 2 of 384 cross and the policy's gradients differ by
  up to 10 %).
- bfloat16 fused against float32 autograd: 5e-2 (measured <= 2e-2) on a batch of ratios near 1, as in
  the first epoch (with ratios spread across the clip boundary, the rounded forward moves a few of them
  across it and the policy's gradients, sums with cancellation, then differ by up to 20 %: a property
  of bfloat16, which the old bf16 path shared at up to 30 %).
"""

import dataclasses
import math

import pytest
import torch
import torch.nn.functional as F

from curiofly.algos.agent import NonFiniteError
from curiofly.algos.ppo import PPO, ppo_loss
from curiofly.algos.ppo_fused import FusedPPOStep, mkldnn_epilogues_available
from curiofly.nets.actor_critic import ActorCritic
from curiofly.nets.precision import bf16_matmul_supported
from curiofly.nets.split_mlp import SplitInputMLP
from curiofly.storage.rollout import Minibatch, TrainBatch, pack_batch
from curiofly.train.config import PPOConfig


def _model(
    heads: int, learn: bool, mm: torch.dtype | None, seed: int = 0, state: bool = False, state_range=0.0
) -> ActorCritic:
    g = torch.Generator().manual_seed(seed)
    model = ActorCritic(num_value_heads=heads, learn_log_std=learn, generator=g, matmul_dtype=mm,
                        state_log_std=state, state_log_std_range=state_range)  # fmt: skip
    with torch.no_grad():  # larger output weights than the init, so that every gradient is non-trivial
        for p in model.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=g))
    return model


def _batch(
    model: ActorCritic, b: int = 384, seed: int = 1, spread: float = 0.3, away: bool = False
) -> TrainBatch:
    """A fixed batch; ``away``: log-ratios in {-spread, 0, spread} +- 0.05, none near the clip boundary
    (so that a forward rounded differently moves no ratio across it)."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(b, 38, generator=g).clamp(-5, 5)
    actions = torch.randn(b, 4, generator=g)
    with torch.no_grad():
        mean, log_std = model.mean_and_log_std(obs)
        if model.state_log_std:  # drawn from the policy: a sigma of 0.3 meets no action 5 sigmas out
            actions = mean + actions * log_std.exp()
        logp = model.log_prob(mean, actions, log_std)
    heads = model.num_value_heads
    if away:
        shift = spread * torch.randint(-1, 2, (b,), generator=g) + 0.05 * torch.randn(b, generator=g)
    else:
        shift = spread * torch.randn(b, generator=g)  # ratios on both sides of the clip range
    return TrainBatch(
        obs=obs,
        actions=actions,
        logp_old=logp + shift,
        advantages=torch.randn(b, generator=g),
        returns=torch.randn(b, heads, generator=g),
        values_old=torch.zeros(b, heads),
    )


def _bf16_forward(self: SplitInputMLP, obs: torch.Tensor) -> torch.Tensor:
    """SplitInputMLP.forward rounded where `fused_loss_and_grads_lowp` rounds (autograd's reference)."""
    bf = torch.bfloat16
    head, tail = obs[:, : self.split].to(bf), obs[:, self.split :].to(bf)
    a1 = F.linear(head, self.first.weight.to(bf), self.first.bias.to(bf))
    h1 = torch.tanh(a1.float()).to(bf)
    a2 = F.linear(torch.cat((h1, tail), 1), self.second.weight.to(bf), self.second.bias.to(bf))
    return F.linear(torch.tanh(a2.float()), self.out.weight, self.out.bias)


def _compare(
    heads, learn, mm, tol, spread, epilogues=None, bf16_reference=False, monkeypatch=None, away=False,
    cfg=None, state=False, state_range=0.0,
):  # fmt: skip
    cfg = cfg or PPOConfig()
    reference = _model(heads, learn, None, state=state, state_range=state_range)  # autograd: the reference
    model = _model(heads, learn, mm, state=state, state_range=state_range)
    batch = _batch(reference, spread=spread, away=away)
    mb = Minibatch(batch.obs, batch.actions, batch.logp_old, batch.advantages, batch.returns)
    if bf16_reference:
        monkeypatch.setattr(SplitInputMLP, "forward", _bf16_forward)
    loss, stats_ref = ppo_loss(reference, mb, cfg)
    loss.backward()
    clip_frac = stats_ref[3].item()
    assert 0.1 < clip_frac < 0.9 or spread == 0.0  # both branches of the clipped surrogate are exercised
    step = FusedPPOStep(
        model, mm or torch.float32, cfg.clip_eps, cfg.ent_coef, cfg.vf_coef, epilogues=epilogues,
        mean_bound=cfg.mean_bound, mean_bound_coef=cfg.mean_bound_coef,
    )  # fmt: skip
    stats = step(pack_batch(batch))
    assert stats.shape == stats_ref.shape
    assert torch.allclose(stats, stats_ref.detach(), rtol=tol, atol=tol * stats_ref.abs().max().item())
    names = [n for n, _ in reference.named_parameters()]
    for name, p, q in zip(names, model.parameters(), reference.parameters(), strict=True):
        assert p.grad is not None and p.grad.dtype == torch.float32 and p.grad.shape == p.shape, name
        rel = ((p.grad - q.grad).norm() / q.grad.norm()).item()
        assert rel < tol, f"{name}: relative gradient error {rel:.2e} > {tol}"
    return step


@pytest.mark.parametrize("heads,learn", [(1, False), (2, True)])
def test_float32_fused_matches_autograd(heads, learn):
    _compare(heads, learn, None, 1e-5, 0.3)


BOUND = PPOConfig(mean_bound=0.3, mean_bound_coef=3.0)
"""A bound that about half the test model's action means exceed, with a cost of the surrogate's size."""


def test_the_bound_loss_is_in_play_on_the_test_batch():
    model = _model(1, True, None)
    mean = model.action_mean(_batch(model).obs)
    outside = (mean.abs() > BOUND.mean_bound).float().mean().item()
    assert 0.2 < outside < 0.8  # both sides of the bound are exercised
    mb = _batch(model)
    mb = Minibatch(mb.obs, mb.actions, mb.logp_old, mb.advantages, mb.returns)
    with_bound = ppo_loss(model, mb, BOUND)[0] - ppo_loss(model, mb, PPOConfig())[0]
    assert with_bound.item() > 0.1  # the bound's cost is not negligible next to the rest


@pytest.mark.parametrize("heads,learn", [(1, False), (2, True)])
def test_float32_fused_matches_autograd_with_the_mean_bound(heads, learn):
    _compare(heads, learn, None, 1e-5, 0.3, cfg=BOUND)


@pytest.mark.parametrize("heads,state_range", [(1, 0.0), (2, 0.0), (2, 0.3)])
def test_float32_fused_matches_autograd_with_a_state_log_std(heads, state_range):
    model = _model(heads, True, None, state=True, state_range=state_range)
    log_std = model.mean_and_log_std(_batch(model).obs)[1]
    assert log_std.shape == (384, 4) and (log_std.std(0) > 0.01).all()  # the offsets are in play
    if state_range:  # squashed where it bends: some offsets near the range, within it
        offsets = (log_std - model.log_std).abs()
        assert offsets.max() < state_range and (offsets > 0.7 * state_range).float().mean() > 0.1
    _compare(heads, True, None, 1e-5, 0.3, state=True, cfg=BOUND, state_range=state_range)


needs_bf16 = pytest.mark.skipif(not bf16_matmul_supported(), reason="no native bfloat16 matmuls here")


@needs_bf16
@pytest.mark.parametrize("heads,learn,state", [(1, False, False), (2, True, False), (2, True, True)])
@pytest.mark.parametrize("epilogues", [True, False])
def test_bf16_fused_matches_autograd_through_the_same_rounding(heads, learn, state, epilogues, monkeypatch):
    """(With a state log-std the base log-std's gradient, a sum over the batch of terms that cancel,
    moves by most of its size under bfloat16's rounding of the offsets: it is held to the same
    rounding here, not to float32.)"""
    if epilogues and not mkldnn_epilogues_available():
        pytest.skip("no oneDNN post-ops in this build")
    step = _compare(heads, learn, torch.bfloat16, 1e-2, 0.5, epilogues, bf16_reference=True,
                    monkeypatch=monkeypatch, away=True, state=state)  # fmt: skip
    assert step.epilogues == epilogues


@needs_bf16
@pytest.mark.parametrize("heads,learn", [(1, False), (2, True)])
@pytest.mark.parametrize("epilogues", [True, False])
def test_bf16_fused_matches_float32_autograd(heads, learn, epilogues):
    if epilogues and not mkldnn_epilogues_available():
        pytest.skip("no oneDNN post-ops in this build")
    _compare(heads, learn, torch.bfloat16, 5e-2, 0.0, epilogues)


@needs_bf16
@pytest.mark.parametrize("epilogues", [True, False])
def test_bf16_fused_matches_float32_autograd_with_the_mean_bound(epilogues):
    if epilogues and not mkldnn_epilogues_available():
        pytest.skip("no oneDNN post-ops in this build")
    _compare(2, True, torch.bfloat16, 5e-2, 0.0, epilogues, cfg=BOUND)


def test_epilogues_detection_and_fallback(monkeypatch):
    if bf16_matmul_supported():  # the shipped torch (2.13.0+cpu) has oneDNN's post-ops
        assert mkldnn_epilogues_available()
    assert not mkldnn_epilogues_available("cuda")
    monkeypatch.setattr(torch.backends.mkldnn, "enabled", False)
    assert not mkldnn_epilogues_available()
    model = _model(1, False, torch.bfloat16)
    assert not FusedPPOStep(model, torch.bfloat16, 0.2, 0.0, 1.0).epilogues
    assert not FusedPPOStep(model, torch.bfloat16, 0.2, 0.0, 1.0, compile=True).epilogues


@needs_bf16
def test_bf16_update_follows_the_float32_update():
    """Two epochs of the bf16 fused update (buffers and .grad tensors reused across minibatches) against
    the float32 autograd update: the same statistics within bf16's rounding, parameters within a few
    Adam steps' worth."""
    cfg = PPOConfig(epochs=2, minibatch_size=96)
    models = [_model(2, True, mm) for mm in (None, torch.bfloat16)]
    batch = _batch(models[0], spread=0.0)
    outs = []
    for model, fused in zip(models, (False, True), strict=True):
        ppo = PPO(model, dataclasses.replace(cfg, fused_update=fused))
        outs.append(ppo.update(batch, torch.Generator().manual_seed(3)))
    for p, q in zip(models[0].parameters(), models[1].parameters(), strict=True):
        assert (p - q).abs().max().item() < 4 * cfg.lr * 8  # 8 minibatches of at most ~lr each
    for key in ("loss/policy", "loss/total", "loss/value", "loss/value_int", "ppo/approx_kl"):
        assert math.isclose(outs[0][key], outs[1][key], rel_tol=5e-2, abs_tol=1e-4), key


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


@pytest.mark.parametrize("heads", [1, 2])
@pytest.mark.parametrize("mm", [None, torch.bfloat16])
@pytest.mark.parametrize("variant", ["plain", "mean-bound", "state-log-std", "state-log-std-squashed"])
def test_update_split_over_two_threads_takes_the_same_steps(heads, mm, variant):
    """update_threads=2 (the policy's steps on one thread, the values' on another) against one thread,
    over three updates (the first runs in one thread, before Adam has its state): every parameter, the
    optimisers' state and every statistic agree."""
    if mm is not None and not bf16_matmul_supported("cpu"):
        pytest.skip("no native bfloat16 matmul on this CPU")
    bound_coef = BOUND.mean_bound_coef if variant == "mean-bound" else 0.0
    cfg = PPOConfig(epochs=2, minibatch_size=100, lr_int=1e-4,  # 384 rows: 3 x 100 and one of 84
                    mean_bound=BOUND.mean_bound, mean_bound_coef=bound_coef)  # fmt: skip
    state, state_range = variant.startswith("state"), 0.3 if variant.endswith("squashed") else 0.0
    models = [_model(heads, True, mm, state=state, state_range=state_range) for _ in range(2)]
    ppos = [PPO(model, cfg, update_threads=n) for model, n in zip(models, (1, 2), strict=True)]
    assert [ppo.update_threads for ppo in ppos] == [1, 2]
    for update in range(3):
        batch = _batch(models[0], seed=10 + update)
        outs = [ppo.update(batch, torch.Generator().manual_seed(update)) for ppo in ppos]
        for (name, p), q in zip(models[0].named_parameters(), models[1].parameters(), strict=True):
            assert torch.allclose(p, q, rtol=1e-6, atol=1e-8), (update, name)
        for key, value in outs[0].items():
            assert math.isclose(value, outs[1][key], rel_tol=1e-5, abs_tol=1e-7), (update, key)
    for opt_a, opt_b in zip(ppos[0].optimizers, ppos[1].optimizers, strict=True):
        for p_a, p_b in zip(opt_a.param_groups[0]["params"], opt_b.param_groups[0]["params"], strict=True):
            a, b = opt_a.state[p_a], opt_b.state[p_b]
            assert a["step"].item() == b["step"].item() == 3 * 2 * 4  # updates x epochs x minibatches
            assert torch.allclose(a["exp_avg_sq"], b["exp_avg_sq"], rtol=1e-5, atol=1e-12)


def test_update_split_refuses_what_couples_the_policy_and_the_values():
    model = _model(1, True, None)
    for field, value in (("grad_clip", "global"), ("desired_kl", 0.01), ("fused_update", False)):
        with pytest.raises(ValueError, match="update_threads=2"):
            PPO(model, dataclasses.replace(PPOConfig(), **{field: value}), update_threads=2)
    with pytest.raises(ValueError, match="update_threads must be 1 or 2"):
        PPO(model, PPOConfig(), update_threads=3)


def test_a_split_update_reports_a_non_finite_value_loss():
    model = _model(1, True, None)
    ppo = PPO(model, PPOConfig(epochs=1, minibatch_size=128), update_threads=2)
    ppo.update(_batch(model), torch.Generator().manual_seed(0))  # (the first update: one thread)
    batch = _batch(model, seed=2)
    batch.returns[5, 0] = math.nan
    with pytest.raises(NonFiniteError, match="total loss is nan"):  # (the first non-finite statistic)
        ppo.update(batch, torch.Generator().manual_seed(1))
