"""The paper's networks: split input, Gaussian policy, value heads, running normalisation."""

import math

import numpy as np
import pytest
import torch

from curiofly.nets import ActorCritic, RunningMeanStd, SplitInputMLP


def test_split_input_layer_sizes():
    net = SplitInputMLP(38, 28, 256, 4)
    assert net.first.weight.shape == (256, 28)
    assert net.second.weight.shape == (256, 266)
    assert net.out.weight.shape == (4, 256)


def test_tail_entries_enter_at_the_second_layer():
    net = SplitInputMLP(38, 28, 256, 1, generator=torch.Generator().manual_seed(0))
    x = torch.zeros(1, 38, requires_grad=True)
    net(x).sum().backward()
    # tail gradient flows only through the second layer's last 10 input columns
    w2 = net.second.weight
    expected_tail = (net.out.weight @ w2[:, 256:]).flatten()  # tanh'(0) = 1 at the zero input's biases
    assert torch.allclose(x.grad[0, 28:], expected_tail, atol=1e-6)


def test_normc_rows_and_seed():
    a = SplitInputMLP(38, 28, 256, 4, out_std=0.01, generator=torch.Generator().manual_seed(3))
    b = SplitInputMLP(38, 28, 256, 4, out_std=0.01, generator=torch.Generator().manual_seed(3))
    assert torch.equal(a.out.weight, b.out.weight)
    assert a.out.weight.norm(dim=1).tolist() == pytest.approx([0.01] * 4, rel=1e-5)
    assert a.first.weight.norm(dim=1).mean().item() == pytest.approx(1.0, rel=1e-5)


def test_heads_and_param_groups():
    one = ActorCritic(num_value_heads=1)
    two = ActorCritic(num_value_heads=2)
    assert one(torch.zeros(2, 38)).values.shape == (2, 1)
    assert two(torch.zeros(2, 38)).values.shape == (2, 2)
    main, cur = set(map(id, two.main_parameters())), set(map(id, two.curiosity_value_parameters()))
    assert not main & cur and main | cur == set(map(id, two.parameters()))
    assert list(one.curiosity_value_parameters()) == []


def test_fixed_sigma_is_not_a_parameter_and_learned_is():
    fixed = ActorCritic()
    learned = ActorCritic(learn_log_std=True)
    assert "log_std" not in dict(fixed.named_parameters()) and fixed.log_std.exp().tolist() == [1.0] * 4
    assert "log_std" in dict(learned.named_parameters())


def test_log_prob_and_entropy_match_torch_normal():
    ac = ActorCritic(log_std_init=-0.5, generator=torch.Generator().manual_seed(0))
    mean = torch.randn(5, 4)
    actions, logp = ac.sample(mean, torch.Generator().manual_seed(1))
    ref = torch.distributions.Normal(mean, torch.full((4,), math.exp(-0.5)))
    assert torch.allclose(logp, ref.log_prob(actions).sum(-1), atol=1e-5)
    assert torch.allclose(ac.log_prob(mean, actions), logp, atol=1e-5)
    assert ac.entropy().item() == pytest.approx(ref.entropy().sum(-1)[0].item(), rel=1e-6)


def test_a_state_log_std_starts_as_the_state_independent_policy_and_matches_torch_normal():
    """state_log_std: the same initial weights and random stream as without (zero offsets), and once the
    offsets are not zero, a per-state sigma whose log-density and entropy are torch.distributions'."""
    plain = ActorCritic(learn_log_std=True, log_std_init=-0.5, generator=torch.Generator().manual_seed(0))
    state = ActorCritic(learn_log_std=True, log_std_init=-0.5, generator=torch.Generator().manual_seed(0),
                        state_log_std=True)  # fmt: skip
    obs = torch.randn(6, 38, generator=torch.Generator().manual_seed(1))
    mean, log_std = state.mean_and_log_std(obs)
    assert torch.equal(mean, plain.action_mean(obs)) and torch.equal(state.value(obs), plain.value(obs))
    assert torch.equal(log_std, plain.log_std.expand(6, 4))
    with torch.no_grad():
        state.policy.out.weight[4:].normal_(0.0, 0.3, generator=torch.Generator().manual_seed(2))
    mean, log_std = state.mean_and_log_std(obs)
    assert log_std.shape == (6, 4) and (log_std.std(0) > 0.01).all()  # it varies from state to state
    noise = torch.randn(6, 4, generator=torch.Generator().manual_seed(3))
    actions, logp = state.sample_with_noise(mean, noise, log_std)
    ref = torch.distributions.Normal(mean, log_std.exp())
    assert torch.allclose(actions, mean + noise * log_std.exp())
    assert torch.allclose(logp, ref.log_prob(actions).sum(-1), atol=1e-5)
    assert torch.allclose(state.log_prob(mean, actions, log_std), logp, atol=1e-5)
    assert state.entropy(log_std).item() == pytest.approx(ref.entropy().sum(-1).mean().item(), rel=1e-6)
    assert state.action_mean(obs).shape == (6, 4) and state(obs).mean.shape == (6, 4)


def test_a_squashed_state_log_std_stays_within_its_range_of_the_base():
    ac = ActorCritic(learn_log_std=True, log_std_init=-1.0, generator=torch.Generator().manual_seed(0),
                     state_log_std=True, state_log_std_range=0.5)  # fmt: skip
    with torch.no_grad():
        ac.policy.out.weight[4:].normal_(0.0, 0.1, generator=torch.Generator().manual_seed(1))
    obs = torch.randn(200, 38, generator=torch.Generator().manual_seed(2))
    offsets = ac.mean_and_log_std(obs)[1] + 1.0  # about the base log-std of -1
    assert offsets.abs().max() <= 0.5 and (offsets.abs() > 0.3).any()  # squashed where it bends
    raw = ac.policy(obs)[:, 4:]
    assert torch.allclose(offsets, 0.5 * torch.tanh(raw / 0.5), atol=1e-6)


def test_running_mean_std_matches_numpy_and_floors_and_clips():
    g = torch.Generator().manual_seed(0)
    a, b = torch.randn(100, 3, generator=g) * 3 + 1, torch.randn(50, 3, generator=g)
    rms = RunningMeanStd((3,), epsilon=0.0)
    rms.update(a)
    rms.update(b)
    data = torch.cat((a, b)).double().numpy()
    assert np.allclose(rms.mean.numpy(), data.mean(0)) and np.allclose(rms.var.numpy(), data.var(0))
    const = RunningMeanStd((1,))
    const.update(torch.ones(10, 1))
    assert const.normalize(torch.tensor([[1.05]])).item() == pytest.approx(0.5, rel=1e-3)  # std floored: 0.1
    assert const.normalize(torch.tensor([[100.0]])).item() == 5.0


def test_bfloat16_second_layer_stays_close_to_float32():
    a = SplitInputMLP(38, 28, 256, 4, out_std=1.0, generator=torch.Generator().manual_seed(0))
    b = SplitInputMLP(38, 28, 256, 4, out_std=1.0, generator=torch.Generator().manual_seed(0),
                      matmul_dtype=torch.bfloat16)  # fmt: skip
    x = torch.randn(64, 38, generator=torch.Generator().manual_seed(1))
    ya, yb = a(x), b(x)
    assert yb.dtype == torch.float32 and (ya - yb).abs().max().item() < 0.05 * ya.abs().max().item()
    yb.sum().backward()
    assert b.second.weight.grad.dtype == torch.float32
