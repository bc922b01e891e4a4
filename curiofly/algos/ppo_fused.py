"""The PPO minibatch step with the backward pass written out (SPEC §4, §5): same loss, same gradients.

`ppo_loss` + ``loss.backward()`` records ~150 small autograd nodes per minibatch; on a CPU that
overhead and the elementwise passes between the matmuls cost more than the matmuls. Here the gradient of
the same loss (clipped surrogate - ent_coef * entropy + vf_coef * sum of the heads' squared errors) is
computed by hand, network by network, with the matmuls of the paper's split-input MLP transposed:

    forward   h1 = tanh(x1 W1' + b1), z = [h1, x2], h2 = tanh(z W2' + b2), out = h2 Wo' + bo
    backward  g_a2 = (g_out Wo) (1 - h2^2), dW2 = g_a2' z, g_a1 = (g_a2 W2[:, :Hd]) (1 - h1^2), dW1 = g_a1' x1

The first layers of all networks share their input and run as one wide matmul (K Hd outputs); above
them, each network's forward and backward run back to back, because the loss is a sum of per-network terms
(the policy term needs only the policy, each value term only its head): its activations are then still
in the cache when the backward reads them. Stacking the three networks into one batched matmul was
measured too and is slower on a 2-core CPU with 2 MB of L2 per core: (3, 512, 256) float32 activations
no longer fit, and every elementwise pass then streams from L3.

With ``matmul_dtype=torch.bfloat16`` the second layer's three matmuls (90 % of the FLOPs) run in
bfloat16 (AMX / avx512_bf16) with float32 accumulation; everything else -- weights, biases, tanh, the
loss, the gradients handed back, the clip and Adam -- stays float32.

The gradient of each parameter tensor is handed back separately, so the per-tensor clip and the two
Adams of `PPO` run unchanged. `tests/algos/test_ppo_fused.py` checks losses and gradients against
`ppo_loss` + autograd on a fixed batch: float32 to 1e-5 relative, bfloat16 to 2e-2.

torch.minimum's gradient splits ties between its arguments; the surrogate's two terms tie exactly when
the ratio is inside the clip range (both paths then give A) or A = 0, so d min / d ratio = A where
r A <= clip(r) A and 0 elsewhere is autograd's value.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from curiofly.nets.actor_critic import ActorCritic

__all__ = ["FusedPPOStep", "fused_loss_and_grads"]

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)

NetWeights = tuple[Tensor, Tensor, Tensor, Tensor]
"""One network's upper layers: W2 (Hd, Hd + O - S) in the matmul dtype, b2 (Hd,), Wo (P, Hd), bo (P,)."""


def _forward(h1: Tensor, x2: Tensor, w: NetWeights) -> tuple[Tensor, Tensor, Tensor]:
    w2, b2, wo, bo = w
    z = torch.cat((h1, x2), 1).to(w2.dtype)  # (b, Hd + O - S)
    h2 = torch.add(torch.mm(z, w2.t()), b2).tanh_()  # (b, Hd) float32: bf16 product + f32 bias
    return z, h2, torch.addmm(bo, h2, wo.t())  # out (b, P)


def _backward(h1: Tensor, z: Tensor, h2: Tensor, w: NetWeights, g_out: Tensor, x1: Tensor) -> list[Tensor]:
    """Gradients (W1, b1, W2, b2, Wo, bo) of one network from its output gradient g_out (b, P)."""
    w2, _, wo, _ = w
    hidden = h1.shape[1]
    g_h2 = g_out @ wo if g_out.shape[1] > 1 else g_out * wo  # (b, Hd); P = 1: an outer product
    g_a2 = torch.ops.aten.tanh_backward(g_h2, h2)  # g_h2 (1 - h2^2), one pass
    g_a2_mm = g_a2.to(z.dtype)
    g_w2 = (g_a2_mm.t() @ z).float()  # (Hd, Hd + O - S)
    g_h1 = (g_a2_mm @ w2[:, :hidden]).float()  # (b, Hd)
    g_a1 = torch.ops.aten.tanh_backward(g_h1, h1)
    return [g_a1.t() @ x1, g_a1.sum(0), g_w2, g_a2.sum(0), g_out.t() @ h2, g_out.sum(0)]


def fused_loss_and_grads(
    rows: Tensor,
    w1: Tensor,
    b1: Tensor,
    nets: list[NetWeights],
    log_std: Tensor,
    split: int,
    act_dim: int,
    clip_eps: float,
    ent_coef: float,
    vf_coef: float,
) -> tuple[Tensor, list[Tensor], Tensor]:
    """PPO loss statistics and the gradient of every weight for one minibatch.

    Args:
        rows: (b, O + A + 2 + H) packed minibatch (`iterate_minibatches`): normalised obs, actions,
            logp_old, advantage, returns per head.
        w1, b1: (K Hd, S), (K Hd,) the K = 1 + H networks' first layers stacked along the output (policy
            first): they share their input, so one matmul serves all.
        nets: per network (policy first, then the H value heads) its `NetWeights`.
        log_std: (A,) the Gaussian's log-std.
        split, act_dim: S and A.
        clip_eps, ent_coef, vf_coef: PPO's constants.

    Returns:
        stats (5 + H,) as `ppo_loss` returns them (policy loss, entropy, approx KL, clip fraction, total
        loss, value loss per head); the gradients, float32: W1, b1, W2, b2, Wo, bo of each network in
        turn; and the gradient of the log-std (A,) (meaningful where it is learned).
    """
    b = rows.shape[0]
    k = len(nets)
    hidden = w1.shape[0] // k
    obs_dim = nets[0][0].shape[1] - hidden + split
    x1, x2 = rows[:, :split].contiguous(), rows[:, split:obs_dim]  # (b, S), (b, O - S)
    actions = rows[:, obs_dim : obs_dim + act_dim]  # (b, A)
    logp_old = rows[:, obs_dim + act_dim]  # (b,)
    adv = rows[:, obs_dim + act_dim + 1]  # (b,)
    returns = rows[:, obs_dim + act_dim + 2 :]  # (b, H)
    h1_all = torch.addmm(b1, x1, w1.t()).tanh_()  # (b, K Hd)
    h1s = h1_all.split(hidden, 1)

    # policy: forward, surrogate, backward (ppo_loss's clipped_surrogate and log_prob)
    z, h2, mean = _forward(h1s[0], x2, nets[0])
    inv_std = torch.exp(-log_std)
    zs = (actions - mean) * inv_std  # (b, A)
    logp = -0.5 * zs.square().sum(1) - (log_std.sum() + act_dim * _LOG_SQRT_2PI)
    log_ratio = logp - logp_old
    ratio = torch.exp(log_ratio)
    unclipped = ratio * adv
    clipped = ratio.clamp(1.0 - clip_eps, 1.0 + clip_eps) * adv
    policy_loss = -torch.minimum(unclipped, clipped).mean()
    g_logp = torch.where(unclipped <= clipped, unclipped, 0.0) * (-1.0 / b)  # dL/dlogp = dL/dr * r
    g_mean = (g_logp.unsqueeze(1) * zs) * inv_std  # dlogp/dmean = z / sigma
    g_log_std = (g_logp.unsqueeze(1) * (zs.square() - 1.0)).sum(0) - ent_coef  # dlogp/dlogstd = z^2 - 1
    grads = _backward(h1s[0], z, h2, nets[0], g_mean, x1)

    # value heads: each squared error and its backward
    value_losses = []
    for i in range(1, k):
        z, h2, v = _forward(h1s[i], x2, nets[i])
        err = v - returns[:, i - 1 : i]  # (b, 1)
        value_losses.append(err.square().mean())
        grads += _backward(h1s[i], z, h2, nets[i], err * (2.0 * vf_coef / b), x1)

    vl = torch.stack(value_losses)  # (H,)
    entropy = (log_std + 0.5 + _LOG_SQRT_2PI).sum()
    loss = policy_loss - ent_coef * entropy + vf_coef * vl.sum()
    approx_kl = ((ratio - 1.0) - log_ratio).mean()
    clip_frac = ((ratio - 1.0).abs() > clip_eps).float().mean()
    stats = torch.cat((torch.stack((policy_loss, entropy, approx_kl, clip_frac, loss)), vl))
    return stats, grads, g_log_std


class FusedPPOStep:
    """Runs `fused_loss_and_grads` on an `ActorCritic` and sets every parameter's ``.grad``.

    The modules keep their float32 parameters (the master weights the optimisers update); this object
    holds the stacked copy of the first layers and (bfloat16) copies of the second layers, refreshed in
    one operation per minibatch.

    Args:
        model: the networks.
        matmul_dtype: dtype of the second layer's matmuls (torch.float32 or torch.bfloat16).
        clip_eps, ent_coef, vf_coef: PPO's constants.
        compile: torch.compile the loss-and-gradient function (one shape; a last minibatch of another
            size runs eager).

    >>> model = ActorCritic(num_value_heads=2)
    >>> step = FusedPPOStep(model, torch.float32, 0.2, 0.01, 1.0)
    >>> rows = torch.randn(8, 38 + 4 + 2 + 2)
    >>> step(rows).shape, model.value_int.second.weight.grad.shape
    (torch.Size([7]), torch.Size([256, 266]))
    """

    def __init__(
        self,
        model: ActorCritic,
        matmul_dtype: torch.dtype,
        clip_eps: float,
        ent_coef: float,
        vf_coef: float,
        compile: bool = False,
    ) -> None:
        nets = [model.policy, model.value] + ([model.value_int] if model.value_int is not None else [])
        self.model = model
        first = [net.first for net in nets]
        self.w1 = torch.cat([layer.weight.detach() for layer in first])  # (K Hd, S) stacked copy
        self.b1 = torch.cat([layer.bias.detach() for layer in first])  # (K Hd,)
        self._first_src = [t for layer in first for t in (layer.weight, layer.bias)]
        hidden = first[0].weight.shape[0]
        self._first_dst = [
            t for pair in zip(self.w1.split(hidden), self.b1.split(hidden), strict=True) for t in pair
        ]
        self._second = [net.second.weight for net in nets]
        self._lower_dtype = matmul_dtype != torch.float32
        self._second_mm = (
            [torch.empty_like(w, dtype=matmul_dtype) for w in self._second] if self._lower_dtype else []
        )
        self.params = [p for net in nets for p in net.parameters()]  # W1, b1, W2, b2, Wo, bo of each
        self.upper_params = [p for net in nets for p in
                             (net.second.weight, net.second.bias, net.out.weight, net.out.bias)]  # fmt: skip
        self._src = self._first_src + (self._second if self._lower_dtype else [])
        self._dst = self._first_dst + self._second_mm
        self.consts = (model.policy.split, model.act_dim, float(clip_eps), float(ent_coef), float(vf_coef))
        self._compiled = torch.compile(fused_loss_and_grads, dynamic=False) if compile else None
        self._compiled_rows: int | None = None

    @torch.no_grad()
    def __call__(self, rows: Tensor) -> Tensor:
        """One minibatch (b, F); returns the (5 + H,) statistics of `ppo_loss` and sets the ``.grad``s."""
        torch._foreach_copy_(self._dst, self._src)  # 1 op: float32 masters -> stacked / bf16 copies
        up = self.upper_params
        second = self._second_mm if self._lower_dtype else self._second
        nets = [(second[i], up[j + 1], up[j + 2], up[j + 3]) for i, j in enumerate(range(0, len(up), 4))]
        fn = fused_loss_and_grads
        if self._compiled is not None:
            if self._compiled_rows is None:
                self._compiled_rows = rows.shape[0]
            if rows.shape[0] == self._compiled_rows:
                fn = self._compiled  # type: ignore[assignment]
        log_std = self.model.log_std
        stats, grads, g_log_std = fn(rows, self.w1, self.b1, nets, log_std, *self.consts)
        for param, grad in zip(self.params, grads, strict=True):
            param.grad = grad
        if isinstance(log_std, nn.Parameter):
            log_std.grad = g_log_std
        return stats
