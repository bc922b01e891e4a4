"""PPO losses and update."""

import math

import pytest
import torch

from curiofly.algos.ppo import PPO, clip_grad_per_tensor_, clipped_surrogate, explained_variance
from curiofly.nets.actor_critic import ActorCritic
from curiofly.storage.rollout import TrainBatch
from curiofly.train.config import PPOConfig


def test_clipped_surrogate_hand_case():
    # ratios 1.5, 0.5, 0.5, 1.5 with advantages +1, +1, -1, -2 and eps = 0.2:
    # min(1.5, 1.2) = 1.2; min(0.5, 0.8) = 0.5; min(-0.5, -0.8) = -0.8; min(-3.0, -2.4) = -3.0
    # mean = (1.2 + 0.5 - 0.8 - 3.0) / 4 = -0.525 -> loss 0.525
    ratio = torch.tensor([1.5, 0.5, 0.5, 1.5])
    old = torch.zeros(4)
    adv = torch.tensor([1.0, 1.0, -1.0, -2.0])
    assert clipped_surrogate(ratio.log(), old, adv, 0.2).item() == pytest.approx(0.525)


def test_clipped_surrogate_gradient_vanishes_where_clipped():
    logp = torch.tensor([math.log(1.5), math.log(1.1)], requires_grad=True)
    clipped_surrogate(logp, torch.zeros(2), torch.ones(2), 0.2).backward()
    assert logp.grad[0].item() == 0.0  # ratio 1.5 > 1.2 with A > 0: clipped, no gradient
    assert logp.grad[1].item() == pytest.approx(-1.1 / 2)  # d(-r/2)/dlogp = -r/2


def test_per_tensor_clip_bounds_each_tensor():
    a = torch.nn.Parameter(torch.zeros(3))
    b = torch.nn.Parameter(torch.zeros(2))
    a.grad = torch.tensor([3.0, 4.0, 0.0])  # norm 5 -> 0.05
    b.grad = torch.tensor([0.01, 0.0])  # norm 0.01 stays
    total = clip_grad_per_tensor_([a, b], 0.05)
    assert a.grad.norm().item() == pytest.approx(0.05, rel=1e-4)
    assert b.grad.tolist() == pytest.approx([0.01, 0.0])
    assert total.item() == pytest.approx(math.hypot(5.0, 0.01))


def test_explained_variance():
    ret = torch.tensor([[1.0], [2.0], [3.0]])
    assert explained_variance(ret, ret).item() == pytest.approx(1.0)
    assert explained_variance(torch.zeros(3, 1) + 2.0, ret).item() == pytest.approx(0.0)


def _batch(b=256, heads=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(b, 38, generator=g)
    return TrainBatch(
        obs=obs,
        actions=torch.randn(b, 4, generator=g),
        logp_old=torch.full((b,), -4 * 0.5 * math.log(2 * math.pi) - 2.0),
        advantages=torch.randn(b, generator=g),
        returns=torch.stack((obs[:, 0], 2 * obs[:, 1]), -1)[:, :heads],
        values_old=torch.zeros(b, heads),
    )


def test_update_returns_floats_and_fits_values():
    torch.manual_seed(0)
    model = ActorCritic(num_value_heads=2, generator=torch.Generator().manual_seed(0))
    ppo = PPO(model, PPOConfig(epochs=4, minibatch_size=64, grad_clip="global", max_grad_norm=1.0, lr=1e-3))
    batch = _batch()
    first = ppo.update(batch, torch.Generator().manual_seed(1))
    for _ in range(5):
        last = ppo.update(batch, torch.Generator().manual_seed(1))
    assert all(isinstance(v, float) for v in last.values())
    assert {"loss/value", "loss/value_int", "ppo/explained_var_int", "ppo/approx_kl"} <= set(last)
    assert last["loss/value"] < first["loss/value"] and last["loss/value_int"] < first["loss/value_int"]
    assert first["ppo/minibatches"] == 16.0


def test_curiosity_head_has_its_own_optimizer():
    model = ActorCritic(num_value_heads=2, generator=torch.Generator().manual_seed(0))
    ppo = PPO(model, PPOConfig(epochs=1, minibatch_size=64, lr_int=1e-12))
    before_c = [p.detach().clone() for p in model.value_int.parameters()]
    before_v = [p.detach().clone() for p in model.value.parameters()]
    ppo.update(_batch(), torch.Generator().manual_seed(1))
    moved_c = max(
        (p - q).abs().max().item() for p, q in zip(model.value_int.parameters(), before_c, strict=True)
    )
    moved_v = max((p - q).abs().max().item() for p, q in zip(model.value.parameters(), before_v, strict=True))
    assert len(ppo.optimizers) == 2 and moved_c < 1e-9 < moved_v


def test_one_head_has_one_optimizer():
    ppo = PPO(ActorCritic(num_value_heads=1), PPOConfig(epochs=1, minibatch_size=128))
    out = ppo.update(_batch(heads=1), torch.Generator().manual_seed(1))
    assert len(ppo.optimizers) == 1 and "loss/value_int" not in out


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="PPOConfig.gamma"):
        PPOConfig(gamma=1.5)
    with pytest.raises(ValueError, match="PPOConfig.grad_clip"):
        PPOConfig(grad_clip="norm")
