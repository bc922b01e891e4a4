"""PPO losses and update."""

import math

import pytest
import torch

from curiofly.algos.ppo import PPO, clip_grad_per_tensor_, clipped_surrogate, explained_variance, ppo_loss
from curiofly.nets.actor_critic import ActorCritic
from curiofly.storage.rollout import Minibatch, TrainBatch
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


def _minibatch(model: ActorCritic, ratios: torch.Tensor, seed: int = 0) -> Minibatch:
    """A minibatch whose old log-probabilities give the probability ratios ``ratios`` (B,)."""
    g = torch.Generator().manual_seed(seed)
    b = ratios.shape[0]
    obs = torch.randn(b, 38, generator=g)
    with torch.no_grad():
        mean = model.action_mean(obs)
        actions = mean + torch.randn(b, 4, generator=g) * model.log_std.exp()
        logp = torch.distributions.Normal(mean, model.log_std.exp()).log_prob(actions).sum(-1)
    return Minibatch(
        obs=obs,
        actions=actions,
        logp_old=logp - ratios.log(),
        advantages=torch.randn(b, generator=g),
        returns=torch.randn(b, model.num_value_heads, generator=g),
    )


def test_ppo_loss_matches_an_independent_computation() -> None:
    """loss = -mean(min(r A, clip(r, 1 - eps, 1 + eps) A)) - c_ent H + c_vf sum_h mean((V_h - G_h)^2),
    with H the Gaussian's entropy (torch.distributions), on non-default coefficients and a learned
    log-std."""
    model = ActorCritic(num_value_heads=2, learn_log_std=True, log_std_init=-0.3,
                        generator=torch.Generator().manual_seed(0))  # fmt: skip
    cfg = PPOConfig(clip_eps=0.1, ent_coef=0.05, vf_coef=0.7)
    ratios = torch.linspace(0.75, 1.25, 64)
    mb = _minibatch(model, ratios)
    loss, stats = ppo_loss(model, mb, cfg)
    with torch.no_grad():
        mean, values = model(mb.obs)
        dist = torch.distributions.Normal(mean, model.log_std.exp())
        r = torch.exp(dist.log_prob(mb.actions).sum(-1) - mb.logp_old)
        torch.testing.assert_close(r, ratios)
        surrogate = -torch.minimum(r * mb.advantages, r.clamp(0.9, 1.1) * mb.advantages).mean()
        entropy = dist.entropy().sum(-1)[0]
        value_losses = ((values - mb.returns) ** 2).mean(0)
        expected = surrogate - 0.05 * entropy + 0.7 * value_losses.sum()
    torch.testing.assert_close(loss.detach(), expected)
    torch.testing.assert_close(stats[0], surrogate)
    torch.testing.assert_close(stats[1], entropy)
    assert stats[3].item() == pytest.approx(float(((ratios - 1).abs() > 0.1).float().mean()))  # clip fraction
    torch.testing.assert_close(stats[5:], value_losses)


def test_entropy_bonus_raises_a_learned_log_std() -> None:
    """With zero advantages only the entropy bonus moves the log-std: it must grow (a bonus, not a cost)."""
    model = ActorCritic(num_value_heads=1, learn_log_std=True, generator=torch.Generator().manual_seed(0))
    ppo = PPO(model, PPOConfig(epochs=3, minibatch_size=64, ent_coef=0.01, grad_clip="none", lr=1e-2))
    batch = _batch(heads=1)._replace(advantages=torch.zeros(256))
    before = model.log_std.detach().clone()
    ppo.update(batch, torch.Generator().manual_seed(1))
    assert (model.log_std.detach() > before + 0.05).all()


@pytest.mark.parametrize("fused", [True, False])
def test_the_mean_bound_pulls_a_saturated_mean_back_and_leaves_an_inner_one(fused: bool) -> None:
    """With zero advantages and no entropy bonus only the bound loss moves the policy: action means
    beyond +-mean_bound move towards it (both signs), and without the loss the policy does not move."""
    batch = _batch(heads=1)._replace(advantages=torch.zeros(256))
    moved = []
    for coef in (0.0, 1.0):
        model = ActorCritic(num_value_heads=1, generator=torch.Generator().manual_seed(0))
        with torch.no_grad():
            model.policy.out.bias.copy_(torch.tensor([3.0, -3.0, 0.0, 0.0]))  # two dims beyond the bound
        cfg = PPOConfig(epochs=2, minibatch_size=64, ent_coef=0.0, grad_clip="none", lr=1e-3,
                        mean_bound_coef=coef, fused_update=fused)  # fmt: skip
        before = model.action_mean(batch.obs).detach()
        PPO(model, cfg).update(batch, torch.Generator().manual_seed(1))
        moved.append(model.action_mean(batch.obs).detach() - before)
    assert moved[0].abs().max().item() < 1e-6
    shift = moved[1].mean(0)
    assert shift[0] < -0.03 and shift[1] > 0.03, shift  # both back towards +-1
    # the inner dims' output rows get no gradient; they move only through the shared hidden layers
    assert moved[1][:, 2:].abs().mean() < 0.1 * moved[1][:, :2].abs().mean()


@pytest.mark.parametrize("fused", [True, False])
@pytest.mark.parametrize("norm_adv", [True, False])
def test_advantages_are_standardised_over_the_update_batch(monkeypatch, norm_adv: bool, fused: bool) -> None:
    """norm_adv: the minibatches see (A - mean A) / std A of the whole batch; without it, A itself
    (in the fused step's packed rows and in the autograd reference's minibatches alike)."""
    import curiofly.algos.ppo as ppo_module
    import curiofly.algos.ppo_fused as fused_module

    seen: list[torch.Tensor] = []
    original = ppo_module.ppo_loss
    original_call = fused_module.FusedPPOStep.__call__

    def spy(model, mb, cfg):
        seen.append(mb.advantages.detach().clone())
        return original(model, mb, cfg)

    def spy_call(self, rows):
        seen.append(rows[:, 38 + 4 + 1].clone())  # packed: obs, actions, logp_old, advantage, returns
        return original_call(self, rows)

    monkeypatch.setattr(ppo_module, "ppo_loss", spy)
    monkeypatch.setattr(fused_module.FusedPPOStep, "__call__", spy_call)
    model = ActorCritic(num_value_heads=1, generator=torch.Generator().manual_seed(0))
    batch = _batch(heads=1)
    batch = batch._replace(advantages=3.0 + 2.0 * batch.advantages)
    PPO(model, PPOConfig(epochs=1, minibatch_size=64, norm_adv=norm_adv, fused_update=fused)).update(batch)
    got = torch.cat(seen).sort().values
    a = batch.advantages
    expected = ((a - a.mean()) / a.std() if norm_adv else a).sort().values
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)


def test_set_learning_rate_scales_each_optimiser_from_its_own_rate() -> None:
    ppo = PPO(ActorCritic(num_value_heads=2), PPOConfig(lr=4e-3, lr_int=1e-3))
    ppo.set_learning_rate(0.25)
    assert [opt.param_groups[0]["lr"] for opt in ppo.optimizers] == pytest.approx([1e-3, 2.5e-4])


@pytest.mark.parametrize("mode", ["per-tensor", "global", "none"])
def test_gradient_clip_follows_the_configured_mode(monkeypatch, mode: str) -> None:
    """What the optimisers step with: each tensor's norm <= max ('per-tensor', the authors'), each
    optimiser's global norm <= max ('global'), or the raw gradient ('none'); ppo/grad_norm is the norm
    before clipping."""
    model = ActorCritic(num_value_heads=2, generator=torch.Generator().manual_seed(0))
    ppo = PPO(model, PPOConfig(epochs=1, minibatch_size=256, grad_clip=mode, max_grad_norm=1e-3))
    norms: list[list[float]] = []
    for opt in ppo.optimizers:
        step = opt.step

        def check_then_step(*args, _opt=opt, _step=step, **kwargs):
            norms.append([float(p.grad.norm()) for g in _opt.param_groups for p in g["params"]])
            return _step(*args, **kwargs)

        monkeypatch.setattr(opt, "step", check_then_step)
    out = ppo.update(_batch(), torch.Generator().manual_seed(1))
    assert len(norms) == 2
    total = math.sqrt(sum(x * x for group in norms for x in group))
    if mode == "per-tensor":
        assert max(max(group) for group in norms) <= 1e-3 * (1 + 1e-4) < total
    elif mode == "global":
        assert all(math.sqrt(sum(x * x for x in group)) == pytest.approx(1e-3, rel=1e-3) for group in norms)
    else:
        assert total == pytest.approx(out["ppo/grad_norm"], rel=1e-4) and total > 1.0
    assert out["ppo/grad_norm"] > 1.0  # before clipping


@pytest.mark.parametrize("fused", [True, False])
def test_desired_kl_adapts_both_rates_minibatch_by_minibatch(monkeypatch, fused: bool) -> None:
    """desired_kl: each minibatch's approximate KL sets the rate of its own step and those after it:
    / 1.5 above 2 x desired, x 1.5 below desired / 2, kept otherwise; lr within [1e-5, 1e-2], lr_int in
    proportion; the rate survives state_dict / load_state_dict (a resumed run)."""
    import curiofly.algos.ppo as ppo_module
    import curiofly.algos.ppo_fused as fused_module

    kls = iter([0.0, 0.0, 0.03, 0.015, 0.5, 0.001, 0.019, 0.021])  # desired 0.01: x, x, /, =, /, x, =, /
    rates: list[tuple[float, float]] = []
    original, original_call = ppo_module.ppo_loss, fused_module.FusedPPOStep.__call__

    def scripted(stats: torch.Tensor) -> torch.Tensor:
        stats = stats.clone()
        stats[2] = next(kls)
        return stats

    def spy(model, mb, cfg):
        rates.append(tuple(opt.param_groups[0]["lr"] for opt in ppo.optimizers))
        loss, stats = original(model, mb, cfg)
        return loss, scripted(stats)

    def spy_call(self, rows):
        rates.append(tuple(opt.param_groups[0]["lr"] for opt in ppo.optimizers))
        return scripted(original_call(self, rows))

    monkeypatch.setattr(ppo_module, "ppo_loss", spy)
    monkeypatch.setattr(fused_module.FusedPPOStep, "__call__", spy_call)
    model = ActorCritic(num_value_heads=2, generator=torch.Generator().manual_seed(0))
    cfg = PPOConfig(epochs=2, minibatch_size=64, lr=6e-3, lr_int=3e-3, desired_kl=0.01, fused_update=fused)
    ppo = PPO(model, cfg)
    out = ppo.update(_batch(), torch.Generator().manual_seed(1))  # 2 epochs x 4 minibatches
    main = [6e-3, 9e-3, 1e-2, 1e-2 / 1.5, 1e-2 / 1.5, 1e-2 / 1.5**2, 1e-2 / 1.5, 1e-2 / 1.5]
    assert [r[0] for r in rates] == pytest.approx(main)  # the rate as each minibatch begins
    assert [r[1] for r in rates] == pytest.approx([m / 2 for m in main])
    assert out["ppo/lr"] == pytest.approx(1e-2 / 1.5**2)
    resumed = PPO(ActorCritic(num_value_heads=2), cfg)
    resumed.load_state_dict(ppo.state_dict())
    assert resumed.learning_rate == pytest.approx(1e-2 / 1.5**2)


def test_desired_kl_floors_the_rate_and_excludes_annealing() -> None:
    model = ActorCritic(num_value_heads=1, generator=torch.Generator().manual_seed(0))
    ppo = PPO(model, PPOConfig(lr=2e-5, desired_kl=0.01))
    ppo._adapt_learning_rate(1.0)
    ppo._adapt_learning_rate(1.0)
    assert ppo.learning_rate == pytest.approx(1e-5)
    with pytest.raises(ValueError, match="desired_kl"):
        PPOConfig(desired_kl=0.01, anneal_lr=True)
    with pytest.raises(ValueError, match="PPOConfig.desired_kl"):
        PPOConfig(desired_kl=-1.0)


@pytest.mark.parametrize("fused", [True, False])
def test_advantage_weights_scale_the_standardised_advantage(fused: bool) -> None:
    """`TrainBatch.weights` multiply the advantages after standardising (`PPOConfig.proximal_clip`):
    one step on the whole batch reports the surrogate at the starting weights, so weights of 2
    double it, weights of 1 change nothing, and a weight of 0 on a row takes it out of the
    surrogate. Applied before standardising, a constant weight would cancel."""
    batch = _batch(b=64)
    # Ratios away from 1, so that some rows are clipped and the test sees the clip's side too.
    batch = batch._replace(logp_old=batch.logp_old + torch.linspace(-0.5, 0.5, 64))

    def model():
        return ActorCritic(num_value_heads=2, generator=torch.Generator().manual_seed(0))

    def policy_loss(weights):
        ppo = PPO(model(), PPOConfig(epochs=1, minibatch_size=64, fused_update=fused, ent_coef=0.0))
        return ppo.update(batch._replace(weights=weights), torch.Generator().manual_seed(1))["loss/policy"]

    plain = policy_loss(None)
    assert policy_loss(torch.ones(64)) == pytest.approx(plain, rel=1e-6)
    assert policy_loss(torch.full((64,), 2.0)) == pytest.approx(2 * plain, rel=1e-5)
    half = torch.ones(64)
    half[32:] = 0.0
    with torch.no_grad():  # by hand: the clipped surrogate of the standardised advantages times w
        net = model()
        logp = net.log_prob(net.mean_and_log_std(batch.obs)[0], batch.actions)
        adv = (batch.advantages - batch.advantages.mean()) / (batch.advantages.std() + 1e-8)
        expected = clipped_surrogate(logp, batch.logp_old, adv * half, 0.2).item()
    assert policy_loss(half) == pytest.approx(expected, rel=1e-4)
    assert expected != pytest.approx(plain, rel=1e-2)
