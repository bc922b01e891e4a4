"""HCM's networks as the paper draws them, one ensemble member at a time, in plain PyTorch layers.

This is the readable version of `curiofly.curiosity.hcm_nets.HCMNetworks` (SPEC §7): `nn.Conv1d`,
`nn.Linear` and `nn.ConvTranspose1d`, one sub-module A and one sub-module B, no stacked weights and no
rewritten matmuls. The fast stacked path is tested against it member by member
(``tests/curiosity/test_hcm_networks.py``); `ReferenceMember.from_stacked` copies member k's weights
out of the stacked ensemble.

Per sub-module, on a 2n-step window of curiosity states (D = 12: position and rotation matrix):

- encoder φ: Conv1d over time (kernel 2, stride 2, D -> C channels) + ReLU, flattened time-major
  (F = C n/2 features); A encodes ζ_back and ζ_fwd with it, B encodes ζ_back with it and the reward
  segment Γ with Linear(n -> F) + ReLU;
- inverse g(φ(ζ_back), φ(target)) -> F̂_WP: Linear(2F -> H) + ReLU, Linear(H -> 9);
- forward f(φ(ζ_back), F_WP) -> φ̂(target): Linear(F + 9 -> H) + ReLU, Linear(H -> F);
- decoder of φ̂ back to the raw target: A ConvTranspose1d(C -> D, kernel 2, stride 2), B Linear(F -> n)
  + ReLU;
- L_I = ½ mean (F̂_WP - F_WP)², L_F = ½ mean (φ̂ - φ(target))² + ½ mean (decoded - raw target)².

>>> from curiofly.curiosity.hcm_nets import HCMNetworks
>>> nets = HCMNetworks(members=2, n=4, state_dim=12, channels=8, hidden=16, generator=torch.Generator())
>>> member = ReferenceMember.from_stacked(nets, 1)
>>> [tuple(x.shape) for x in member.losses(torch.zeros(3, 8, 14, dtype=torch.float64), reward_offset=4)]
[(3,), (3,), (3,), (3,)]
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from curiofly.curiosity.ensemble import EnsembleLinear, EnsembleStridedConv1d, EnsembleStridedConvTranspose1d
from curiofly.curiosity.hcm_nets import WAYPOINT_DIM, HCMNetworks, SubmoduleMLP
from curiofly.curiosity.segments import waypoints

__all__ = ["ReferenceMember", "ReferenceSubmodule"]


def _half_mse(prediction: Tensor, target: Tensor) -> Tensor:
    """½ mean of squared errors per sample: (B, ...) -> (B,)."""
    return 0.5 * (prediction - target).pow(2).flatten(1).mean(1)


class ReferenceSubmodule(nn.Module):
    """One sub-module: A (``kind='a'``, predicts ζ_fwd) or B (``kind='b'``, predicts Γ)."""

    def __init__(self, kind: str, n: int, state_dim: int, channels: int, hidden: int) -> None:
        super().__init__()
        self.kind, self.n, self.channels = kind, n, channels
        features = channels * (n // 2)
        self.encoder = nn.Conv1d(state_dim, channels, 2, stride=2)
        self.reward_encoder: nn.Linear | None = nn.Linear(n, features) if kind == "b" else None
        self.inverse = nn.Sequential(
            nn.Linear(2 * features, hidden), nn.ReLU(), nn.Linear(hidden, WAYPOINT_DIM)
        )
        self.forward_model = nn.Sequential(
            nn.Linear(features + WAYPOINT_DIM, hidden), nn.ReLU(), nn.Linear(hidden, features)
        )
        self.decoder: nn.Module = (
            nn.ConvTranspose1d(channels, state_dim, 2, stride=2) if kind == "a" else nn.Linear(features, n)
        )

    def encode(self, segment: Tensor) -> Tensor:
        """φ: (B, n, D) -> (B, F), the convolution's output flattened time-major."""
        return torch.relu(self.encoder(segment.transpose(1, 2))).transpose(1, 2).flatten(1)

    def losses(self, back: Tensor, fwd: Tensor, gamma: Tensor) -> tuple[Tensor, Tensor]:
        """(L_I, L_F), each (B,), from ζ_back (B, n, D), ζ_fwd (B, n, D) and Γ (B, n)."""
        wp = waypoints(back, fwd)  # (B, 9) F_WP
        phi_back = self.encode(back)
        if self.reward_encoder is None:
            target, phi_target = fwd, self.encode(fwd)
        else:
            target, phi_target = gamma, torch.relu(self.reward_encoder(gamma))
        wp_hat = self.inverse(torch.cat([phi_back, phi_target], 1))
        phi_hat = self.forward_model(torch.cat([phi_back, wp], 1))
        if self.kind == "a":  # (B, F) time-major -> (B, C, n/2) -> (B, D, n) -> (B, n, D)
            image = phi_hat.view(-1, self.n // 2, self.channels).transpose(1, 2)
            decoded = self.decoder(image).transpose(1, 2)
        else:
            decoded = torch.relu(self.decoder(phi_hat))
        return _half_mse(wp_hat, wp), _half_mse(phi_hat, phi_target) + _half_mse(decoded, target)


class ReferenceMember(nn.Module):
    """Member k of HCM's ensemble: one sub-module A and one sub-module B."""

    def __init__(self, n: int, state_dim: int = 12, channels: int = 8, hidden: int = 256) -> None:
        super().__init__()
        self.n, self.state_dim = n, state_dim
        self.a = ReferenceSubmodule("a", n, state_dim, channels, hidden)
        self.b = ReferenceSubmodule("b", n, state_dim, channels, hidden)

    def losses(self, windows: Tensor, reward_offset: int) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """(L_I of A, L_F of A, L_I of B, L_F of B), each (B,), on stored window rows (B, 2n, D + 2):
        the curiosity state in channels 0 ... D - 1, Γ's value in channel D (rows ``reward_offset`` ...
        ``reward_offset + n - 1``)."""
        n, d = self.n, self.state_dim
        back, fwd = windows[:, :n, :d], windows[:, n:, :d]
        gamma = windows[:, reward_offset : reward_offset + n, d]
        return (*self.a.losses(back, fwd, gamma), *self.b.losses(back, fwd, gamma))

    @classmethod
    def from_stacked(cls, nets: HCMNetworks, k: int) -> ReferenceMember:
        """Member ``k`` of a stacked ensemble, its weights copied into plain layers (float64: the
        reference computes in double precision)."""
        hidden = nets.mlp_a.inverse_hidden.weight.shape[2]
        member = cls(nets.n, nets.state_dim, nets.channels, hidden).double()
        a, b = member.a, member.b
        assert isinstance(a.decoder, nn.ConvTranspose1d) and isinstance(b.decoder, nn.Linear)
        assert b.reward_encoder is not None
        with torch.no_grad():
            _copy_conv(a.encoder, nets.encoder_a, k)
            _copy_conv(b.encoder, nets.encoder_b, k)
            _copy_mlp(a, nets.mlp_a, k)
            _copy_mlp(b, nets.mlp_b, k)
            _copy_deconv(a.decoder, nets.decoder_a, k)
            _copy_linear(b.reward_encoder, nets.reward_encoder_b, k)
            _copy_linear(b.decoder, nets.decoder_b, k)
        return member


def _copy_linear(ref: nn.Linear, stacked: EnsembleLinear, k: int) -> None:
    ref.weight.copy_(stacked.weight[k].t())  # stacked (K, in, out)
    ref.bias.copy_(stacked.bias[k, 0])


def _copy_conv(ref: nn.Conv1d, stacked: EnsembleStridedConv1d, k: int) -> None:
    c_in, c_out = stacked.c_in, stacked.linear.weight.shape[2]
    # stacked[k, tap * c_in + c, o] = weight[o, c, tap]
    ref.weight.copy_(stacked.linear.weight[k].view(2, c_in, c_out).permute(2, 1, 0))
    assert ref.bias is not None
    ref.bias.copy_(stacked.linear.bias[k, 0])


def _copy_deconv(ref: nn.ConvTranspose1d, stacked: EnsembleStridedConvTranspose1d, k: int) -> None:
    # stacked[k, i, tap * c_out + c] = weight[i, c, tap]
    ref.weight.copy_(stacked.weight[k].view(stacked.weight.shape[1], 2, stacked.c_out).permute(0, 2, 1))
    assert ref.bias is not None
    ref.bias.copy_(stacked.bias[k, 0, 0])


def _copy_mlp(ref: ReferenceSubmodule, mlp: SubmoduleMLP, k: int) -> None:
    layers = (ref.inverse[0], ref.inverse[2], ref.forward_model[0], ref.forward_model[2])
    stacked = (mlp.inverse_hidden, mlp.inverse_out, mlp.forward_hidden, mlp.forward_out)
    for layer, source in zip(layers, stacked, strict=True):
        assert isinstance(layer, nn.Linear)
        _copy_linear(layer, source, k)
