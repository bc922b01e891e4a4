"""The stacked HCM ensemble equals independent plain PyTorch networks, member by member (the reference is
`curiofly.curiosity.hcm_reference`)."""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

from curiofly.curiosity.ensemble import (
    EnsembleLinear,
    EnsembleStridedConv1d,
    EnsembleStridedConvTranspose1d,
    clip_grad_norm_per_member,
)
from curiofly.curiosity.hcm_nets import HCMNetworks
from curiofly.curiosity.hcm_reference import ReferenceMember

N_SEG, D, C, H = 6, 12, 8, 32


def _linear(layer: EnsembleLinear, k: int) -> nn.Linear:
    ref = nn.Linear(layer.weight.shape[1], layer.weight.shape[2])
    with torch.no_grad():
        ref.weight.copy_(layer.weight[k].t())
        ref.bias.copy_(layer.bias[k, 0])
    return ref.double()


def _conv(layer: EnsembleStridedConv1d, k: int) -> nn.Conv1d:
    c_out = layer.linear.weight.shape[2]
    ref = nn.Conv1d(layer.c_in, c_out, 2, stride=2)
    with torch.no_grad():  # weight[o, c, tap] = stacked[k, tap * c_in + c, o]
        ref.weight.copy_(layer.linear.weight[k].view(2, layer.c_in, c_out).permute(2, 1, 0))
        ref.bias.copy_(layer.linear.bias[k, 0])
    return ref.double()


def _deconv(layer: EnsembleStridedConvTranspose1d, k: int) -> nn.ConvTranspose1d:
    c_in = layer.weight.shape[1]
    ref = nn.ConvTranspose1d(c_in, layer.c_out, 2, stride=2)
    with torch.no_grad():  # weight[i, c, tap] = stacked[k, i, tap * c_out + c]
        ref.weight.copy_(layer.weight[k].view(c_in, 2, layer.c_out).permute(0, 2, 1))
        ref.bias.copy_(layer.bias[k, 0, 0])
    return ref.double()


def _reference_losses(nets: HCMNetworks, k: int, windows: torch.Tensor, offset: int) -> list[torch.Tensor]:
    """[L_I A, L_F A, L_I B, L_F B] of member k, each (B,), from the plain reference networks."""
    return list(ReferenceMember.from_stacked(nets, k).losses(windows.double(), offset))


def _windows(shape: tuple[int, ...], n: int, seed: int) -> torch.Tensor:
    """Stored rows of 2n-step windows: [state (D), Γ, 1], positions of metres as in flight."""
    g = torch.Generator().manual_seed(seed)
    w = torch.randn(*shape, 2 * n, D + 2, generator=g)
    w[..., :3] *= 5.0
    w[..., D + 1] = 1.0
    return w


def _losses(nets: HCMNetworks, windows: torch.Tensor, offset: int):
    n = nets.n
    return nets.losses(windows[..., :n, :], windows[..., n:, :].contiguous(), offset)


@pytest.mark.parametrize("members", [1, 3])
@pytest.mark.parametrize("offset_kind", ["paper", "code"])
def test_ensemble_equals_independent_networks(members: int, offset_kind: str) -> None:
    n = 8
    offset = n if offset_kind == "paper" else n // 2
    nets = HCMNetworks(members, n, D, C, H, generator=torch.Generator().manual_seed(1))
    shared = _windows((1, N_SEG), n, seed=2)
    distinct = _windows((members, N_SEG), n, seed=3)
    la_s, lb_s = _losses(nets, shared, offset)
    la_d, lb_d = _losses(nets, distinct, offset)
    for k in range(members):
        ref_s = _reference_losses(nets, k, shared[0], offset)
        ref_d = _reference_losses(nets, k, distinct[k], offset)
        for got, ref in zip((la_s.inverse, la_s.forward, lb_s.inverse, lb_s.forward), ref_s, strict=True):
            torch.testing.assert_close(got[k].double(), ref, rtol=1e-4, atol=1e-5)
        for got, ref in zip((la_d.inverse, la_d.forward, lb_d.inverse, lb_d.forward), ref_d, strict=True):
            torch.testing.assert_close(got[k].double(), ref, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("offset_kind", ["paper", "code"])
def test_kind_by_kind_losses_equal_the_joint_ones_and_their_gradients(offset_kind: str) -> None:
    """losses_a / losses_b (what the training computes, one kind per thread) against losses (ζ_back's
    two encoders in one matmul): the same losses, and the same gradients for every parameter."""
    n, members = 8, 3
    offset = n if offset_kind == "paper" else n // 2
    nets = HCMNetworks(members, n, D, C, H, generator=torch.Generator().manual_seed(11))
    windows = _windows((members, N_SEG), n, seed=12)
    back, fwd = windows[..., :n, :], windows[..., n:, :].contiguous()
    params = list(nets.parameters())

    def gradients(losses) -> list[torch.Tensor]:
        total = sum(x.inverse.sum() + 0.5 * x.forward.sum() for x in losses)
        return torch.autograd.grad(total, params, allow_unused=True)

    joint = nets.losses(back, fwd, offset)
    split = (nets.losses_a(back, fwd), nets.losses_b(back, fwd, offset))
    for got, want in zip(split, joint, strict=True):
        torch.testing.assert_close(got.inverse, want.inverse)
        torch.testing.assert_close(got.forward, want.forward)
    for got, want in zip(gradients(split), gradients(joint), strict=True):
        assert (got is None) == (want is None)
        if got is not None:
            torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-6)


def test_single_member_equals_its_slot_in_a_larger_ensemble() -> None:
    """K = 1 with member 2's weights gives member 2's losses: members do not interact."""
    n = 6
    big = HCMNetworks(4, n, D, C, H, generator=torch.Generator().manual_seed(5))
    one = HCMNetworks(1, n, D, C, H, generator=torch.Generator().manual_seed(6))
    one.load_state_dict({name: value[2:3] for name, value in big.state_dict().items()})
    windows = _windows((1, N_SEG), n, seed=7)
    for got_big, got_one in zip(_losses(big, windows, n), _losses(one, windows, n), strict=True):
        torch.testing.assert_close(got_big.inverse[2:3], got_one.inverse)
        torch.testing.assert_close(got_big.forward[2:3], got_one.forward)


def test_gradients_of_members_are_independent() -> None:
    """A loss of member 0 alone leaves every other member's gradient at zero."""
    n = 4
    nets = HCMNetworks(3, n, D, C, H, generator=torch.Generator().manual_seed(8))
    la, lb = _losses(nets, _windows((3, N_SEG), n, seed=9), n)
    (la.inverse[0] + la.forward[0] + lb.inverse[0] + lb.forward[0]).sum().backward()
    for p in nets.parameters():
        assert p.grad is not None
        assert torch.all(p.grad[1:] == 0)


@pytest.mark.parametrize("rows", ["shared", "distinct"])
def test_gradients_equal_the_reference_networks(rows: str) -> None:
    """Every parameter's gradient of the training loss equals the plain networks' (autograd through
    nn.Conv1d, nn.Linear, nn.ConvTranspose1d), member by member: the hand-written backward of the
    row-pair matmuls and the expanded reconstruction train the same networks."""
    n, members, offset, beta = 6, 2, 6, 0.7
    nets = HCMNetworks(members, n, D, C, H, generator=torch.Generator().manual_seed(11))
    windows = _windows((1 if rows == "shared" else members, N_SEG), n, seed=12)
    la, lb = _losses(nets, windows, offset)
    sum(((1 - beta) * x.inverse + beta * x.forward).mean(1).sum() for x in (la, lb)).backward()
    grads = copy.deepcopy(nets)  # the gradients in the stacked layout, read out like weights below
    for target, p in zip(grads.parameters(), nets.parameters(), strict=True):
        assert p.grad is not None
        target.data = p.grad.clone()
    for k in range(members):
        ref = ReferenceMember.from_stacked(nets, k)
        i_a, f_a, i_b, f_b = ref.losses(windows[0 if rows == "shared" else k].double(), offset)
        (((1 - beta) * i_a + beta * f_a).mean() + ((1 - beta) * i_b + beta * f_b).mean()).backward()
        mapped = ReferenceMember.from_stacked(grads, k)  # member k's stacked gradients, plain layout
        for (name, p), q in zip(ref.named_parameters(), mapped.parameters(), strict=True):
            assert p.grad is not None
            torch.testing.assert_close(q, p.grad, rtol=1e-4, atol=1e-6, msg=f"member {k}: {name}")


def test_clip_grad_norm_per_member_clips_each_member_alone() -> None:
    p = nn.Parameter(torch.zeros(2, 3))
    q = nn.Parameter(torch.zeros(2, 1, 4))
    p.grad = torch.tensor([[3.0, 0.0, 0.0], [0.3, 0.0, 0.0]])
    q.grad = torch.tensor([[[4.0, 0.0, 0.0, 0.0]], [[0.4, 0.0, 0.0, 0.0]]])
    norms = clip_grad_norm_per_member([p, q], max_norm=1.0)
    torch.testing.assert_close(norms, torch.tensor([5.0, 0.5]))
    torch.testing.assert_close(p.grad[0, 0], torch.tensor(3.0 / 5.0), atol=1e-5, rtol=0)
    torch.testing.assert_close(p.grad[1, 0], torch.tensor(0.3))  # under the limit: untouched


def test_strided_layers_match_torch_convolutions() -> None:
    g = torch.Generator().manual_seed(10)
    conv = EnsembleStridedConv1d(2, D, C, 2, generator=g)
    deconv = EnsembleStridedConvTranspose1d(2, C, D, 2, generator=g)
    x = torch.randn(2, 3, 10, D, generator=g)
    y = torch.randn(2, 3, 5, C, generator=g)
    for k in range(2):
        ref = _conv(conv, k)(x[k].double().transpose(1, 2)).transpose(1, 2)
        torch.testing.assert_close(conv(x)[k].double(), ref, rtol=1e-5, atol=1e-6)
        ref = _deconv(deconv, k)(y[k].double().transpose(1, 2)).transpose(1, 2)
        torch.testing.assert_close(deconv(y)[k].double(), ref, rtol=1e-5, atol=1e-6)
    shared = conv(x[:1])  # a leading 1 broadcasts to both members
    torch.testing.assert_close(shared[1], conv(x[:1].expand(2, -1, -1, -1))[1])
