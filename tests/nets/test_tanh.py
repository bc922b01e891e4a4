"""The networks' tanh (2 sigmoid(2x) - 1): close to tanh in absolute terms, right at the extremes, the same
derivative, in place where asked, and ``torch.tanh`` in a traced export."""

from __future__ import annotations

import math

import pytest
import torch

from curiofly.nets.tanh import SIGMOID_FORM_MIN_NUMEL, tanh, tanh_

X = torch.cat(
    (torch.linspace(-30.0, 30.0, 600_001), torch.logspace(-12, 0, 1000), -torch.logspace(-12, 0, 1000))
)


def test_tanh_is_within_a_few_float32_ulps_of_one_everywhere():
    exact = torch.tanh(X.double())
    assert (tanh(X).double() - exact).abs().max() < 2.5e-7  # measured 1.8e-7; torch.tanh's own: 3e-8
    assert torch.equal(tanh(X), tanh_(X.clone()))  # the two forms compute the same numbers


def test_small_tensors_take_torch_tanh_and_large_ones_the_sigmoid_form():
    small, large = torch.full((SIGMOID_FORM_MIN_NUMEL - 1,), 0.3), torch.full((SIGMOID_FORM_MIN_NUMEL,), 0.3)
    assert torch.equal(tanh(small), torch.tanh(small)) and torch.equal(
        tanh_(small.clone()), torch.tanh(small)
    )
    form = torch.sigmoid(large * 2).mul(2).sub(1)
    assert torch.equal(tanh(large), form) and torch.equal(tanh_(large.clone()), form)
    assert not torch.equal(form, torch.tanh(large))  # 0.3 is one of the inputs where the two round apart


def test_tanh_saturates_exactly_and_keeps_nan():
    pad = torch.zeros(SIGMOID_FORM_MIN_NUMEL)  # the sigmoid form, not torch.tanh's small-tensor path
    out = tanh(torch.cat((torch.tensor([-math.inf, -100.0, 100.0, math.inf, math.nan]), pad)))[:5]
    assert out[:4].tolist() == [-1.0, -1.0, 1.0, 1.0] and math.isnan(out[4])
    assert tanh(torch.zeros(3)).tolist() == [0.0, 0.0, 0.0]


def test_tanh_is_odd_to_rounding_and_monotone():
    x = torch.linspace(-8.0, 8.0, 100_001)
    y = tanh(x)
    assert (y + tanh(-x)).abs().max() < 2.5e-7
    assert (y.diff() >= 0).all()


def test_its_gradient_is_one_minus_tanh_squared():
    x = torch.linspace(-6.0, 6.0, 4 * SIGMOID_FORM_MIN_NUMEL, dtype=torch.float32, requires_grad=True)
    tanh(x).sum().backward()
    assert x.grad is not None
    expected = 1.0 - torch.tanh(x.detach().double()) ** 2
    assert (x.grad.double() - expected).abs().max() < 1e-6


def test_tanh_in_place_writes_into_its_argument():
    x = torch.linspace(-3.0, 3.0, SIGMOID_FORM_MIN_NUMEL)
    out = tanh_(x)
    assert out is x and torch.allclose(
        x, torch.tanh(torch.linspace(-3.0, 3.0, SIGMOID_FORM_MIN_NUMEL)), atol=2.5e-7
    )


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_a_traced_export_records_torch_tanh(dtype):
    class Net(torch.nn.Module):
        def forward(self, x):
            return tanh(x)

    x = torch.randn(4, SIGMOID_FORM_MIN_NUMEL).to(dtype)
    traced = torch.jit.trace(Net(), x)
    kinds = {n.kind() for n in traced.graph.nodes()}
    assert "aten::tanh" in kinds and "aten::sigmoid" not in kinds
    assert torch.equal(traced(x), torch.tanh(x))
