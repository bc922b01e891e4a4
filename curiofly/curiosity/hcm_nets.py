"""HCM's sub-modules A (state-action-state) and B (state-action-reward) as stacked ensembles (SPEC §7).

Each kind is K independently initialised networks held as one set of stacked weights. Per member:

- encoder φ over a segment: Conv1d over time (kernel 2, stride 2, D = 12 -> 8 channels) + ReLU, flattened
  time-major (8 x n/2 = 400 features for n = 100); A uses it for ζ_back and ζ_fwd alike (shared weights,
  as the authors' code), B for ζ_back while Γ gets Linear(n -> 400) + ReLU;
- inverse g(φ(ζ_back), φ(target)) -> F̂_WP: Linear(800 -> 256) + ReLU, Linear(256 -> 9);
- forward f(φ(ζ_back), F_WP) -> φ̂(target): Linear(409 -> 256) + ReLU, Linear(256 -> 400);
- decoder of φ̂ back to the raw target: A a transposed convolution (8 -> 12 channels, kernel 2, stride
  2), B Linear(400 -> n) + ReLU;
- L_I = ½ mean (F̂_WP - F_WP)², L_F = ½ mean (φ̂ - φ(target))² + ½ mean (decoded - raw target)².

As in the authors' code, gradients of both losses flow into the encoders, including through the target
features φ(ζ_fwd) and φ(Γ).

Two exact rewritings keep the memory traffic small (it, not the matmuls, dominates on a CPU):

- the convolutions, and the part of A's reconstruction error that touches the raw segment, are matmuls
  over a half-window's row pairs read in place from the stored rows [state, Γ, 1]: (K, B n/2, 2 (D + 2))
  -> (K, B n/2, 8), the constant channel carrying the bias and Γ meeting zero weights;
- A's reconstruction error per position p, ‖y_p W + c - x_p‖² (y_p = φ̂ at p, W the 8 -> 24 decoder
  weight, c its bias, x_p the two raw steps), is expanded as y_p W Wᵀ y_pᵀ + 2 y_p·(W cᵀ) - 2 y_p·(x_p Wᵀ)
  + ‖c - x_p‖², so the (K, B, n, 12) decoded segment is never materialised.

These parts that touch raw positions run in float32 even under bfloat16 autocast; the MLP layers (almost
all of the FLOPs) follow the autocast setting.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from curiofly.curiosity.ensemble import EnsembleLinear, EnsembleStridedConv1d, EnsembleStridedConvTranspose1d
from curiofly.curiosity.segments import waypoints

__all__ = ["HCMNetworks", "SubmoduleLosses", "SubmoduleMLP"]

WAYPOINT_DIM = 9


class SubmoduleLosses(NamedTuple):
    """Per-member, per-sample losses of one kind; each (K, B) float32."""

    inverse: Tensor  # L_I
    forward: Tensor  # L_F, reconstruction term included


def _half_mse(prediction: Tensor, target: Tensor) -> Tensor:
    """½ mean of squared errors over the last dimension, in float32."""
    prediction = prediction.float()
    return 0.5 * F.mse_loss(prediction, target.float().expand_as(prediction), reduction="none").mean(-1)


def _mlp_dtype(device: torch.device) -> torch.dtype:
    """The dtype autocast gives matmuls here (float32 when autocast is off)."""
    if torch.is_autocast_enabled(device.type):
        return torch.get_autocast_dtype(device.type)
    return torch.float32


class SubmoduleMLP(nn.Module):
    """The inverse and forward models of K sub-modules of one kind (features F, hidden H)."""

    def __init__(self, members: int, features: int, hidden: int, *, generator: torch.Generator):
        super().__init__()
        g = generator
        self.inverse_hidden = EnsembleLinear(members, 2 * features, hidden, generator=g)
        self.inverse_out = EnsembleLinear(members, hidden, WAYPOINT_DIM, generator=g)
        self.forward_hidden = EnsembleLinear(members, features + WAYPOINT_DIM, hidden, generator=g)
        self.forward_out = EnsembleLinear(members, hidden, features, generator=g)

    def forward(self, phi_back: Tensor, phi_target: Tensor, wp: Tensor) -> tuple[Tensor, Tensor]:
        """(K, B, F), (K, B, F), (K, B, 9) -> F̂_WP (K, B, 9), φ̂ (K, B, F)."""
        wp_hat = self.inverse_out(torch.relu(self.inverse_hidden(phi_back, phi_target)))
        phi_hat = self.forward_out(torch.relu(self.forward_hidden(phi_back, wp.to(phi_back.dtype))))
        return wp_hat, phi_hat


class HCMNetworks(nn.Module):
    """K sub-modules A and K sub-modules B with all their weights stacked per kind.

    >>> g = torch.Generator().manual_seed(0)
    >>> nets = HCMNetworks(members=2, n=4, state_dim=12, channels=8, hidden=16, generator=g)
    >>> back = fwd = torch.zeros(2, 3, 4, 14)  # K = 2 members, B = 3 segments of n = 4 steps, 12 + 2 numbers
    >>> [tuple(x.shape) for x in nets.losses(back, fwd, reward_offset=4)[1]]  # B's L_I and L_F
    [(2, 3), (2, 3)]
    """

    def __init__(
        self, members: int, n: int, state_dim: int, channels: int, hidden: int, *, generator: torch.Generator
    ):
        super().__init__()
        self.members = members
        self.n = n
        self.state_dim = state_dim
        self.channels = channels
        self.features = channels * (n // 2)
        g, k, f = generator, members, self.features
        self.encoder_a = EnsembleStridedConv1d(k, state_dim, channels, 2, generator=g)
        self.mlp_a = SubmoduleMLP(k, f, hidden, generator=g)
        self.decoder_a = EnsembleStridedConvTranspose1d(k, channels, state_dim, 2, generator=g)
        self.encoder_b = EnsembleStridedConv1d(k, state_dim, channels, 2, generator=g)
        self.reward_encoder_b = EnsembleLinear(k, n, f, generator=g)
        self.mlp_b = SubmoduleMLP(k, f, hidden, generator=g)
        self.decoder_b = EnsembleLinear(k, f, n, generator=g)

    def kind_parameters(self) -> dict[str, list[nn.Parameter]]:
        """The parameters of sub-modules A and of B (each clipped per network on its own)."""
        a = [self.encoder_a, self.mlp_a, self.decoder_a]
        b = [self.encoder_b, self.reward_encoder_b, self.mlp_b, self.decoder_b]
        return {name: [p for m in mods for p in m.parameters()] for name, mods in (("a", a), ("b", b))}

    def _pair_weight(self, weight: Tensor, bias: Tensor | None, width: int) -> Tensor:
        """A conv weight (K, 2 D, C) as rows over a row pair of ``width`` stored numbers per step.

        Stored rows are [state (D), Γ, 1]: the Γ rows get zeros, the constant channel of the pair's first
        step carries the bias (so no separate bias pass is needed). Returns (K, 2 width, C).
        """
        k, _, c = weight.shape
        d = self.state_dim
        rows = weight.view(k, 2, d, c)
        extra = weight.new_zeros(k, 2, width - d, c)
        if bias is not None:
            extra = torch.cat([weight.new_zeros(k, 2, width - d - 1, c), _tap0(bias, k, c)], 2)
        return torch.cat([rows, extra], 2).reshape(k, 2 * width, c)

    def _conv(self, half: Tensor, weight: Tensor) -> Tensor:
        """Row pairs of a half-window (K or 1, B, n, W) times (K, 2 W, C) -> (K, B, n/2, C), float32."""
        k_in, b, rows, width = half.shape
        k, _, c = weight.shape
        pairs = half.float().reshape(k_in, b * (rows // 2), 2 * width)  # a view: the stored rows in place
        # Shared rows (k_in = 1) meet every member's weight through a stride-0 batch, without K copies.
        out = _RowPairMatmul.apply(pairs.expand(k, -1, -1), weight.transpose(1, 2).contiguous())
        return out.view(k, b, rows // 2, c)

    def _reconstruction_a(self, phi_hat: Tensor, xw: Tensor, target: Tensor) -> Tensor:
        """½ mean ‖decoder_a(φ̂) - ζ_fwd‖², expanded (see the module docstring); float32.

        Args:
            phi_hat: (K, B, F) φ̂(ζ_fwd), time-major (position, channel).
            xw: (K, B, n/2, C) x_p W_aᵀ at ζ_fwd's positions.
            target: (K or 1, B, n, D) raw ζ_fwd.
        """
        k, c, d = self.members, self.channels, self.state_dim
        y = phi_hat.float().view(k, -1, self.n // 2, c)  # (K, B, P, C)
        w = self.decoder_a.weight  # (K, C, 2 D)
        bias = self.decoder_a.bias.view(k, 1, d).repeat(1, 1, 2)  # (K, 1, 2 D): c, tiled over the taps
        gram = torch.bmm(w, w.transpose(1, 2))  # (K, C, C)
        wc = torch.bmm(w, bias.transpose(1, 2)).view(k, 1, 1, c)  # (K, 1, 1, C)
        yg = torch.bmm(y.view(k, -1, c), gram).view_as(y)
        quad = torch.linalg.vecdot(yg, y).sum(-1)  # Σ_p y W Wᵀ yᵀ
        lin = (y.sum(2) * wc.view(k, 1, c)).sum(-1) - torch.linalg.vecdot(y, xw).sum(
            -1
        )  # Σ_p y·(W cᵀ - x_p Wᵀ)
        x = target.float()
        x_sum = x.sum(2)  # (K|1, B, D): Σ over the n steps
        x_sq = torch.linalg.vector_norm(x, dim=(2, 3)).square()  # (K|1, B); one pass, no x² materialised
        const = (self.n // 2) * bias.pow(2).sum((1, 2)).view(k, 1) - 2.0 * (x_sum * bias[:, :, :d]).sum(-1)
        total = quad + 2.0 * lin + const + x_sq  # Σ_p ‖y_p W + c - x_p‖²
        return 0.5 * total.clamp(min=0.0) / (self.n * d)

    def losses(
        self, back: Tensor, fwd: Tensor, reward_offset: int
    ) -> tuple[SubmoduleLosses, SubmoduleLosses]:
        """L_I and L_F of every member of A and of B on stored rows of segments.

        Args:
            back: (K, B, n, D + 2) the rows of ζ_back, one minibatch per member (member k of A and of B
                share row k), or (1, B, n, D + 2) shared by all members. Numbers per step: the
                curiosity state (D), Γ's value, and a constant 1.
            fwd: rows of ζ_fwd, likewise.
            reward_offset: first window row of Γ (window rows 0 ... n - 1 are back, n ... 2n - 1 fwd).

        Returns:
            (losses of A, losses of B), each (K, B). ζ_back meets A's and B's encoders in one matmul
            here; `losses_a` and `losses_b` compute the same losses (up to float32 rounding) kind by kind,
            with nothing shared, so that two threads may run them (HCM's ``train_threads``).
        """
        with torch.autocast(back.device.type, enabled=False):  # raw positions: float32
            enc_a, enc_b = self._encoder_a(back.shape[-1]), self._encoder_b(back.shape[-1])
            conv_a, conv_b = self._conv(back, torch.cat([enc_a, enc_b], 2)).split(self.channels, -1)
        wp = self._waypoints(back, fwd)
        loss_a = self._losses_a(conv_a, enc_a, back, fwd, wp)
        return loss_a, self._losses_b(conv_b, back, fwd, reward_offset, wp)

    def losses_a(self, back: Tensor, fwd: Tensor) -> SubmoduleLosses:
        """A's (state-action-state) losses alone; arguments as `losses`."""
        with torch.autocast(back.device.type, enabled=False):
            enc = self._encoder_a(back.shape[-1])
            conv = self._conv(back, enc)
        return self._losses_a(conv, enc, back, fwd, self._waypoints(back, fwd))

    def losses_b(self, back: Tensor, fwd: Tensor, reward_offset: int) -> SubmoduleLosses:
        """B's (state-action-reward) losses alone; arguments as `losses`."""
        with torch.autocast(back.device.type, enabled=False):
            conv = self._conv(back, self._encoder_b(back.shape[-1]))
        return self._losses_b(conv, back, fwd, reward_offset, self._waypoints(back, fwd))

    def _encoder_a(self, width: int) -> Tensor:
        return self._pair_weight(self.encoder_a.linear.weight, self.encoder_a.linear.bias, width)

    def _encoder_b(self, width: int) -> Tensor:
        return self._pair_weight(self.encoder_b.linear.weight, self.encoder_b.linear.bias, width)

    def _waypoints(self, back: Tensor, fwd: Tensor) -> Tensor:
        """F_WP of the segments, (K, B, 9) float32."""
        d = self.state_dim
        wp = waypoints(back[..., :d], fwd[..., :d]).float()
        return wp.expand(self.members, back.shape[1], WAYPOINT_DIM)

    def _features(self, conv: Tensor) -> Tensor:
        """ReLU of a (K, B, n/2, C) convolution output as (K, B, F) features, cast once to the MLPs' dtype
        (not at every matmul that reads them)."""
        dtype = _mlp_dtype(conv.device)
        features = torch.relu(conv.to(dtype, memory_format=torch.contiguous_format))
        return features.view(self.members, -1, self.features)

    def _losses_a(
        self, conv_back: Tensor, enc: Tensor, back: Tensor, fwd: Tensor, wp: Tensor
    ) -> SubmoduleLosses:
        """A's losses from ζ_back's convolution (K, B, n/2, C), A's encoder as pair weights and F_WP."""
        k, d = self.members, self.state_dim
        with torch.autocast(back.device.type, enabled=False):  # raw positions: float32
            dec_t = self.decoder_a.weight.view(k, self.channels, 2, d).permute(0, 2, 3, 1)  # W_aᵀ by tap
            dec_t = self._pair_weight(dec_t.reshape(k, 2 * d, self.channels), None, fwd.shape[-1])
            # One matmul for ζ_fwd: A's encoder and W_aᵀ (the reconstruction's x_p W_aᵀ) side by side.
            both = self._conv(fwd, torch.cat([enc, dec_t], 2))
            conv_fwd, xw = both.split(self.channels, -1)  # split, not slicing: no zero-filled gradients
        phi_back, phi_fwd = self._features(conv_back), self._features(conv_fwd)
        wp_hat, phi_hat = self.mlp_a(phi_back, phi_fwd, wp)
        with torch.autocast(back.device.type, enabled=False):
            recon = self._reconstruction_a(phi_hat, xw, fwd[..., :d])
        return SubmoduleLosses(_half_mse(wp_hat, wp), _half_mse(phi_hat, phi_fwd) + recon)

    def _losses_b(
        self, conv_back: Tensor, back: Tensor, fwd: Tensor, reward_offset: int, wp: Tensor
    ) -> SubmoduleLosses:
        """B's losses from ζ_back's convolution (K, B, n/2, C) and F_WP."""
        k, n, d = self.members, self.n, self.state_dim
        reward = torch.cat([back[..., reward_offset:, d], fwd[..., :reward_offset, d]], -1).float()
        phi_back = self._features(conv_back)
        phi_reward = torch.relu(self.reward_encoder_b(reward.expand(k, back.shape[1], n).contiguous()))
        wp_hat, phi_hat = self.mlp_b(phi_back, phi_reward, wp)
        decoded = torch.relu(self.decoder_b(phi_hat))  # (K, B, n)
        recon = _half_mse(decoded, reward)
        return SubmoduleLosses(_half_mse(wp_hat, wp), _half_mse(phi_hat, phi_reward) + recon)


class _RowPairMatmul(torch.autograd.Function):
    """pairs (K, R, 2 W) times a weight given transposed, (K, C, 2 W) -> (K, R, C); no gradient for the
    stored rows.

    For C = 8-16 outputs MKL multiplies by a row-major (2 W, C) weight several times slower than by the
    transposed view of a (C, 2 W) one, and autograd would compute the weight's gradient, pairsᵀ g, in the
    slow orientation too; here it is gᵀ pairs, (K, C, 2 W), in the fast one (docs/performance.md).
    """

    @staticmethod
    def forward(ctx: Any, pairs: Tensor, weight_t: Tensor) -> Tensor:
        ctx.save_for_backward(pairs)
        return torch.bmm(pairs, weight_t.transpose(1, 2))

    @staticmethod
    def backward(ctx: Any, grad: Tensor) -> tuple[None, Tensor]:
        (pairs,) = ctx.saved_tensors
        return None, torch.bmm(grad.transpose(1, 2), pairs)


def _tap0(bias: Tensor, k: int, c: int) -> Tensor:
    """(K, 1, C) bias -> (K, 2, 1, C): on the constant channel of the pair's first step, 0 on the second."""
    return torch.cat([bias.view(k, 1, 1, c), bias.new_zeros(k, 1, 1, c)], 1)
