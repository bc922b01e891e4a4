"""The PPO minibatch step with the backward pass written out (SPEC §4, §5): same loss, same gradients.

`ppo_loss` + ``loss.backward()`` records ~150 small autograd nodes per minibatch; on a CPU that
overhead and the elementwise passes between the matmuls cost more than the matmuls. Here the gradient of
the same loss (clipped surrogate - ent_coef * entropy + vf_coef * sum of the heads' squared errors, plus
the action mean's bound loss where `PPOConfig.mean_bound_coef` > 0) is
computed by hand, network by network, with the matmuls of the paper's split-input MLP transposed:

    forward   h1 = tanh(x1 W1' + b1), z = [h1, x2], h2 = tanh(z W2' + b2), out = h2 Wo' + bo
    backward  g_a2 = (g_out Wo) (1 - h2^2), dW2 = g_a2' z, g_a1 = (g_a2 W2[:, :Hd]) (1 - h1^2), dW1 = g_a1' x1

The first layers of all networks share their input and run as one wide matmul (K Hd outputs); above
them, each network's forward and backward run back to back, because the loss is a sum of per-network terms
(the policy term needs only the policy, each value term only its head): its activations are then still
in the cache when the backward reads them. Stacking the three networks into one batched matmul was
measured too and is slower on a 2-core CPU with 2 MB of L2 per core: (3, 512, 256) float32 activations
no longer fit, and every elementwise pass then streams from L3.

With ``matmul_dtype=torch.bfloat16``, `fused_loss_and_grads_lowp`: every hidden-layer matmul (forward,
input gradient, weight gradient: all but the tiny output layers) multiplies bfloat16 operands with
float32 accumulation (AMX / avx512_bf16), the biases folded into the matmuls through a ones column, the
first layer's tanh fused into its matmul (oneDNN post-op); the master weights, h2, the output layers,
the loss, the gradients handed back, the clip and Adam stay float32.

The gradient of each parameter tensor is handed back separately, so the per-tensor clip and the two
Adams of `PPO` run unchanged. `tests/algos/test_ppo_fused.py` checks losses and gradients against
`ppo_loss` + autograd on fixed batches: float32 to 1e-5 relative; bfloat16 against float32 autograd
to 5e-2 (measured <= 2e-2 where no ratio sits at the clip boundary), and against autograd through the
same bfloat16 forward to 1e-2.

torch.minimum's gradient splits ties between its arguments; the surrogate's two terms tie exactly when
the ratio is inside the clip range (both paths then give A) or A = 0, so d min / d ratio = A where
r A <= clip(r) A and 0 elsewhere is autograd's value.
"""

from __future__ import annotations

import math
import threading
import warnings
from collections.abc import Callable
from typing import Any, Literal, NamedTuple

import torch
from torch import Tensor, nn

from curiofly.algos.ppo_config import PPOConfig
from curiofly.nets.actor_critic import ActorCritic
from curiofly.nets.tanh import tanh_

__all__ = [
    "AdamHyper",
    "AdamTensors",
    "FusedPPOStep",
    "clip_per_tensor_",
    "fused_loss_and_grads",
    "fused_loss_and_grads_lowp",
    "fused_steps_lowp",
    "mkldnn_epilogues_available",
]


NetWeights = tuple[Tensor, Tensor, Tensor, Tensor]
"""One network's upper layers: W2 (Hd, Hd + O - S) in the matmul dtype, b2 (Hd,), Wo (P, Hd), bo (P,)."""


def _surrogate(
    out: Tensor,
    actions: Tensor,
    logp_old: Tensor,
    adv: Tensor,
    log_std: Tensor,
    clip_eps: float,
    ent_coef: float,
    mean_bound: float,
    mean_bound_coef: float,
    state_std: bool,
    state_range: float,
) -> tuple[tuple[Tensor, Tensor, Tensor, Tensor, Tensor], Tensor, Tensor]:
    """The clipped surrogate of `ppo_loss` and its gradients: ((policy loss, ratio - 1, log-ratio,
    the batch mean of sum_a log sigma, the mean's bound loss), dL/dout (b, P) float32 (the bound loss's
    included), dL/dlog_std (A,) including the entropy bonus's -ent_coef).

    ``out`` is the policy network's output: the mean (b, A), and with ``state_std`` after it the
    per-state offsets (b, A) of the log-std (`ActorCritic.state_log_std`), squashed to
    state_range tanh(raw / state_range) where state_range > 0.
    Written in few operations (each costs several microseconds at these sizes, more than its arithmetic).
    """
    b, act_dim = actions.shape
    squashed = log_std  # tanh of the offsets where they are squashed (else unused)
    if state_std:
        mean = out[:, :act_dim]
        if state_range > 0.0:
            squashed = torch.tanh(out[:, act_dim:] * (1.0 / state_range))
            ls = squashed * state_range + log_std  # (b, A)
        else:
            ls = out[:, act_dim:] + log_std
        ls_sum = ls.sum(1)  # (b,)
    else:
        mean = out
        ls = log_std  # (A,)
        ls_sum = log_std.sum()
    inv_std = torch.exp(-ls)
    zs = (actions - mean).mul_(inv_std)  # (b, A)
    zs2 = zs.square()
    log_sqrt_2pi = 0.5 * math.log(2.0 * math.pi)  # (a local: TorchScript reads no module globals)
    log_ratio = zs2.sum(1).mul_(-0.5).sub_(logp_old).sub_(ls_sum + act_dim * log_sqrt_2pi)  # (b,)
    ratio = torch.exp(log_ratio)
    unclipped = ratio * adv
    clipped = ratio.clamp(1.0 - clip_eps, 1.0 + clip_eps).mul_(adv)
    policy_loss = torch.minimum(unclipped, clipped).mean().neg_()
    g_logp = unclipped.masked_fill_(unclipped > clipped, 0.0).mul_(-1.0 / b)  # dL/dlogp = dL/dr * r
    g_mean = zs.mul_(inv_std).mul_(g_logp.unsqueeze(1))  # dlogp/dmean = z / sigma
    if mean_bound_coef > 0.0:  # coef * mean_b sum_a excess^2, the excess beyond [-bound, bound] signed
        excess = (mean - mean_bound).clamp_(min=0.0) - (-mean_bound - mean).clamp_(min=0.0)
        bound_loss = excess.square().sum().mul_(mean_bound_coef / b)
        g_mean.add_(excess.mul_(2.0 * mean_bound_coef / b))
    else:
        bound_loss = torch.zeros((), dtype=g_mean.dtype, device=g_mean.device)
    if state_std:  # dlogp/dlog sigma = z^2 - 1 per sample; the entropy bonus is -ent_coef * its batch mean
        g_ls = zs2.sub_(1.0).mul_(g_logp.unsqueeze(1)).sub_(ent_coef / b)  # (b, A)
        g_log_std = g_ls.sum(0)
        g_raw = g_ls * (1.0 - squashed.square()) if state_range > 0.0 else g_ls
        g_out = torch.cat((g_mean, g_raw), 1)
        ls_mean = ls_sum.mean()
    else:
        g_log_std = torch.mv(zs2.sub_(1.0).t(), g_logp).sub_(ent_coef)  # dlogp/dlogstd = z^2 - 1
        g_out = g_mean
        ls_mean = ls_sum
    return (policy_loss, ratio.sub_(1.0), log_ratio, ls_mean, bound_loss), g_out, g_log_std


def _stats(
    policy: tuple[Tensor, Tensor, Tensor, Tensor, Tensor],
    value_losses: list[Tensor],
    log_std: Tensor,
    clip_eps: float,
    ent_coef: float,
    vf_coef: float,
) -> Tensor:
    """`ppo_loss`'s statistics (5 + H,) from the surrogate's terms and the heads' squared errors."""
    policy_loss, ratio_m1, log_ratio, log_std_sum, bound_loss = policy  # (log_std_sum: its batch mean)
    entropy = log_std_sum + log_std.shape[0] * (0.5 + 0.5 * math.log(2.0 * math.pi))
    loss = policy_loss - ent_coef * entropy + bound_loss
    if value_losses:  # (none in the policy's share of a split update, `FusedPPOStep(nets="policy")`)
        vl_sum = value_losses[0]
        for v in value_losses[1:]:
            vl_sum = vl_sum + v
        loss = loss + vf_coef * vl_sum
    approx_kl = (ratio_m1 - log_ratio).mean()
    clip_frac = (ratio_m1.abs() > clip_eps).float().mean()
    return torch.stack([policy_loss, entropy, approx_kl, clip_frac, loss] + value_losses)


def _forward(h1: Tensor, x2: Tensor, w: NetWeights) -> tuple[Tensor, Tensor, Tensor]:
    w2, b2, wo, bo = w
    z = torch.cat((h1, x2), 1).to(w2.dtype)  # (b, Hd + O - S)
    h2 = tanh_(torch.add(torch.mm(z, w2.t()), b2))  # (b, Hd) float32: bf16 product + f32 bias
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
    mean_bound: float = 1.0,
    mean_bound_coef: float = 0.0,
    state_std: bool = False,
    state_range: float = 0.0,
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
        clip_eps, ent_coef, vf_coef, mean_bound, mean_bound_coef: PPO's constants (`PPOConfig`).
        state_std, state_range: the policy's output holds per-state log-std offsets after the mean,
            squashed to +-state_range where > 0 (`_surrogate`).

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
    h1_all = tanh_(torch.addmm(b1, x1, w1.t()))  # (b, K Hd)
    h1s = h1_all.split(hidden, 1)

    # policy: forward, surrogate, backward (ppo_loss's clipped_surrogate and log_prob)
    z, h2, out = _forward(h1s[0], x2, nets[0])
    policy, g_out, g_log_std = _surrogate(
        out, actions, logp_old, adv, log_std, clip_eps, ent_coef, mean_bound, mean_bound_coef, state_std,
        state_range,
    )  # fmt: skip
    grads = _backward(h1s[0], z, h2, nets[0], g_out, x1)

    # value heads: each squared error and its backward
    value_losses = []
    for i in range(1, k):
        z, h2, v = _forward(h1s[i], x2, nets[i])
        err = v - returns[:, i - 1 : i]  # (b, 1)
        value_losses.append(err.square().mean())
        grads += _backward(h1s[i], z, h2, nets[i], err * (2.0 * vf_coef / b), x1)
    stats = _stats(policy, value_losses, log_std, clip_eps, ent_coef, vf_coef)
    return stats, grads, g_log_std


def clip_per_tensor_(grads: list[Tensor], max_norm: float) -> Tensor:
    """Scale each gradient tensor in ``grads`` to norm <= ``max_norm`` separately (TF's clip_by_norm per
    variable, as the authors' code); returns each tensor's norm before clipping (P,)."""
    norms = torch.stack(torch._foreach_norm(grads))  # (P,)
    scale = (max_norm / (norms + 1e-6)).clamp_(max=1.0)
    torch._foreach_mul_(grads, scale.unbind())
    return norms


AdamTensors = tuple[list[Tensor], list[Tensor], list[Tensor], list[Tensor], list[Tensor]]
"""Parameters under one set of Adam hyperparameters with their gradient buffers and
``torch.optim.Adam(fused=True)``'s state: (params, grads, exp_avgs, exp_avg_sqs, steps)."""
AdamHyper = tuple[float, float, float, float]
"""(lr, beta1, beta2, eps) of one `AdamTensors`. (Tuples, not NamedTuples: TorchScript resolves no
NamedTuple inside a list here.)"""


def fused_steps_lowp(
    packed: Tensor,
    picks: list[Tensor],
    bufs: LowpBuffers,
    bufs_last: LowpBuffers,
    st: LowpState,
    masters: list[Tensor],
    copies: list[Tensor],
    low_grads: list[Tensor],
    grads: list[Tensor],
    log_std: Tensor,
    log_std_grad: Tensor | None,
    clipped: list[Tensor],
    max_norm: float,
    adam: list[AdamTensors],
    hyper: list[AdamHyper],
    split: int,
    obs_dim: int,
    act_dim: int,
    clip_eps: float,
    ent_coef: float,
    vf_coef: float,
    mean_bound: float,
    mean_bound_coef: float,
    state_std: bool,
    state_range: float,
    epilogues: bool,
    with_policy: bool,
) -> tuple[Tensor, Tensor]:
    """Every minibatch step of an update (`fused_loss_and_grads_lowp`, the per-tensor clip, Adam) in one
    call, for `FusedPPOStep.steps`: TorchScript runs it without Python's GIL, so that two of them (the
    policy's and the value heads' shares, `curiofly.algos.ppo_split`) run side by side on two cores.

    Args:
        packed: (B, F) the packed batch; picks: per minibatch its row indices, in order; bufs,
            bufs_last: the `LowpBuffers` of a full minibatch and of one of another size (an epoch's
            last; TorchScript takes no list of NamedTuples here).
        st, masters, copies, low_grads, grads: `FusedPPOStep`'s state, its float32 master weights and
            their low-precision copies, its gradients in the matmul dtype and their float32 buffers.
        log_std, log_std_grad: the log-std, and where it is learned the buffer its gradient goes to.
        clipped: the gradients to clip (``grads`` and the log-std's); max_norm: the per-tensor bound
            (<= 0: no clip).
        adam, hyper: the Adam groups to step after each minibatch, and their hyperparameters.
        split, ..., with_policy: `fused_loss_and_grads_lowp`'s constants.

    Returns:
        the summed statistics of the minibatches and, per minibatch, the squared norm of all ``clipped``
        gradients before clipping.
    """
    sums = torch.zeros(0)
    squares: list[Tensor] = []
    for j in range(len(picks)):
        rows = packed.index_select(0, picks[j])
        torch._foreach_copy_(copies, masters)
        stats, g_log_std = fused_loss_and_grads_lowp(
            rows, bufs if rows.shape[0] == bufs.xa.shape[0] else bufs_last, st, log_std, split, obs_dim,
            act_dim, clip_eps, ent_coef, vf_coef, mean_bound, mean_bound_coef, state_std, state_range,
            epilogues, with_policy,
        )  # fmt: skip
        torch._foreach_copy_(grads, low_grads)
        if g_log_std is not None and log_std_grad is not None:
            log_std_grad.copy_(g_log_std)
        if max_norm > 0:
            norms = clip_per_tensor_(clipped, max_norm)
        else:
            norms = torch.stack(torch._foreach_norm(clipped))
        squares.append(norms.square().sum())
        for k in range(len(adam)):
            params, grads_k, exp_avgs, exp_avg_sqs, steps = adam[k]
            lr, beta1, beta2, eps = hyper[k]
            torch._foreach_add_(steps, 1)
            torch._fused_adam_(
                params,
                grads_k,
                exp_avgs,
                exp_avg_sqs,
                [],
                steps,
                lr=lr,
                beta1=beta1,
                beta2=beta2,
                weight_decay=0.0,
                eps=eps,
                amsgrad=False,
                maximize=False,
            )
        sums = stats if j == 0 else sums + stats
    return sums, torch.stack(squares)


_SCRIPTED_STEPS: list[Callable[..., tuple[Tensor, Tensor]]] = []  # fused_steps_lowp's run form, once
_SCRIPTING = threading.Lock()


def _scripted_steps() -> Callable[..., tuple[Tensor, Tensor]]:
    """`fused_steps_lowp` through TorchScript (built on first use): it runs without the GIL. torch 2.13
    marks ``torch.jit.script`` deprecated, and no other form runs a loop of eager operators GIL-free
    (``torch.compile`` measured slower on this step, docs/performance.md); where scripting fails, the
    Python function runs instead (the same arithmetic; two threads then serialise on the GIL)."""
    with _SCRIPTING:  # (warnings.catch_warnings is process-wide: one thread at a time here)
        if _SCRIPTED_STEPS:
            return _SCRIPTED_STEPS[0]
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                _SCRIPTED_STEPS.append(torch.jit.script(fused_steps_lowp))
        except Exception as exc:  # noqa: BLE001  (any scripting failure: the eager function is exact)
            warnings.warn(f"fused_steps_lowp runs eagerly (TorchScript failed: {exc})", stacklevel=2)
            _SCRIPTED_STEPS.append(fused_steps_lowp)
    return _SCRIPTED_STEPS[0]


def mkldnn_epilogues_available(device: str | torch.device = "cpu") -> bool:
    """True where oneDNN's linear with a fused tanh (``torch.ops.mkldnn._linear_pointwise``) runs bfloat16
    on ``device``: CPU builds with oneDNN enabled (torch 2.13.0+cpu has it). Elsewhere (CUDA, builds
    without oneDNN, ``torch.backends.mkldnn.enabled = False``) `fused_loss_and_grads_lowp` runs a plain
    matmul and tanh instead."""
    if torch.device(device).type != "cpu" or not torch.backends.mkldnn.is_available():
        return False
    if not torch.backends.mkldnn.enabled or not hasattr(torch.ops.mkldnn, "_linear_pointwise"):
        return False
    try:  # the op exists but may refuse bfloat16 (a CPU without bf16 support in this build)
        x, w = torch.ones(2, 2, dtype=torch.bfloat16), torch.ones(2, 2, dtype=torch.bfloat16)
        y = torch.ops.mkldnn._linear_pointwise(x, w, None, "tanh", [], "")
    except (RuntimeError, NotImplementedError):
        return False
    return bool(torch.allclose(y.float(), torch.full((2, 2), math.tanh(2.0)), rtol=2e-2))


class LowpBuffers(NamedTuple):
    """`fused_loss_and_grads_lowp`'s inputs for one minibatch size, in the matmul dtype, with the views
    it writes through: ``xa`` = [x1 | 1 | 0...] (b, Fa) and ``zs`` = per network [h1 | x2 | 1 | 0...]
    (K, b, Fz)."""

    xa: Tensor  # (b, Fa)
    xa_x1: Tensor  # xa[:, :S]
    xa_t: Tensor  # xa' (Fa, b)
    zs_h1: Tensor  # zs[:, :, :Hd] (K, b, Hd)
    zs_x2: Tensor  # zs[:, :, Hd : Hd + O - S]
    z: list[Tensor]  # zs[i] (b, Fz)
    z_h1: list[Tensor]  # zs[i][:, :Hd]


class LowpState(NamedTuple):
    """`fused_loss_and_grads_lowp`'s weights (low-precision copies, refreshed from the float32 masters
    every minibatch) and the buffers its gradients are written to."""

    w1a: Tensor  # (K Hd, Fa): [W1 | b1 | 0] of every network
    w2a_t: list[Tensor]  # per network [W2 | b2 | 0]' (Fz, Hd), a view of a (Hd, Fz) buffer
    w2a_h1: list[Tensor]  # per network W2[:, :Hd] (Hd, Hd), a view of the same buffer
    outs: list[tuple[Tensor, Tensor, Tensor]]  # per network Wo (P, Hd), Wo' and bo (P,): float32 masters
    g1: list[Tensor]  # per network [dW1 | db1 | .]' (Fa, Hd), the matmul dtype
    g2: list[Tensor]  # per network [dW2 | db2 | .] (Hd, Fz), the matmul dtype
    gwo: list[Tensor]  # per network dWo (P, Hd) float32
    gbo: list[Tensor]  # per network dbo (P,) float32


def fused_loss_and_grads_lowp(
    rows: Tensor,
    bufs: LowpBuffers,
    st: LowpState,
    log_std: Tensor,
    split: int,
    obs_dim: int,
    act_dim: int,
    clip_eps: float,
    ent_coef: float,
    vf_coef: float,
    mean_bound: float,
    mean_bound_coef: float,
    state_std: bool,
    state_range: float,
    epilogues: bool,
    with_policy: bool = True,
) -> tuple[Tensor, Tensor | None]:
    """`fused_loss_and_grads` with every hidden-layer matmul in a low-precision dtype (bfloat16).

    The inputs of the two hidden layers live in preallocated buffers in the matmul dtype with a ones
    column: ``xa`` = [x1 | 1 | 0...] (b, Fa) and, per network, ``zs[i]`` = [h1 | x2 | 1 | 0...] (b, Fz);
    the ones fold the biases into the matmuls, so the bias gradients come out of the weight-gradient
    matmuls (no sums, no bias passes):

        forward   h1 = tanh(xa W1a')  (all networks, one matmul, tanh fused)
                  h2 = tanh(z W2a')  float32 tanh;  out = h2 Wo' + bo  float32
        backward  g_a2 = (g_out Wo) (1 - h2^2);  [dW2 | db2] = g_a2' z
                  g_a1 = (g_a2 W2[:, :Hd]) (1 - h1^2);  [dW1 | db1]' = xa' g_a1

    Memory traffic, not arithmetic, sets the elementwise cost here (a minibatch's activations, and
    Adam's pass over the weights between minibatches, overflow the 2 MB L2): hence bfloat16 wherever a
    value is only a matmul operand, and float32 only for h2 (the output layer and tanh').
    oneDNN's tanh post-op pays on the first layer (one call for all networks, bfloat16 out, instead of
    a float32 (b, K Hd) pre-activation, a tanh pass and a cast); on the second layer a float32 tanh
    after the matmul measured faster than the post-op plus a cast, and a fused (g_a2 W2) * (1 - h1^2)
    (oneDNN's binary post-op) slower than a matmul and ``tanh_backward``, which needs no 1 - h1^2 pass.

    Args:
        rows: (b, O + A + 2 + H) packed minibatch, as `fused_loss_and_grads`.
        bufs: the minibatch-size buffers (`LowpBuffers`): ``xa``, ``zs`` and their views.
        st: the weights and the gradient buffers (`LowpState`).
        log_std, split, act_dim, clip_eps, ent_coef, vf_coef, mean_bound, mean_bound_coef, state_std,
            state_range: as `fused_loss_and_grads`; obs_dim: O.
        epilogues: the first layer through oneDNN's fused tanh (`mkldnn_epilogues_available`); False:
            a plain matmul and tanh (the same arithmetic up to rounding).
        with_policy: False: the networks are value heads only (the values' share of a split update,
            `curiofly.algos.ppo_split`), the first of them the returns' column 0.

    Returns:
        stats (5 + H,) and dL/dlog_std (A,) (without the policy: the H value losses and None); the
        gradients are written into ``st``: per network
        [dW1 | db1 | .]' (Fa, Hd) and [dW2 | db2 | .] (Hd, Fz) in the matmul dtype, dWo and dbo float32.
        Every view, weight and output buffer is built once (`FusedPPOStep`): at these sizes each slicing
        or allocation costs about as much as a small elementwise pass.
    """
    b = rows.shape[0]
    k = len(st.outs)
    hidden = st.outs[0][0].shape[1]
    dtype = bufs.xa.dtype
    actions = rows[:, obs_dim : obs_dim + act_dim]  # (b, A)
    logp_old = rows[:, obs_dim + act_dim]  # (b,)
    adv = rows[:, obs_dim + act_dim + 1]  # (b,)
    returns = rows[:, obs_dim + act_dim + 2 :]  # (b, H)
    bufs.xa_x1.copy_(rows[:, :split])  # cast into the buffers (ones columns untouched)
    bufs.zs_x2.copy_(rows[:, split:obs_dim])  # x2 of every network
    if epilogues:
        h1 = torch.ops.mkldnn._linear_pointwise(bufs.xa, st.w1a, None, "tanh", [], "")  # (b, K Hd)
    else:
        h1 = tanh_(torch.mm(bufs.xa, st.w1a.t()).float()).to(dtype)
    bufs.zs_h1.copy_(h1.view(b, k, hidden).transpose(0, 1))
    value_losses: list[Tensor] = []
    g_log_std: Tensor | None = None
    policy: tuple[Tensor, Tensor, Tensor, Tensor, Tensor] | None = None
    first_head = int(with_policy)  # the network of the returns' column 0
    for i in range(k):
        z = bufs.z[i]
        wo, wo_t, bo = st.outs[i]
        h2 = tanh_(torch.mm(z, st.w2a_t[i]).float())  # (b, Hd) float32
        out = torch.addmm(bo, h2, wo_t)  # (b, P)
        if i < first_head:
            policy, g_out, g_log_std = _surrogate(
                out, actions, logp_old, adv, log_std, clip_eps, ent_coef, mean_bound, mean_bound_coef,
                state_std, state_range,
            )  # fmt: skip
            g_h2 = torch.mm(g_out, wo)  # (b, Hd)
        else:
            err = out - returns[:, i - first_head : i - first_head + 1]  # (b, 1)
            value_losses.append(err.square().mean())
            g_out = err * (2.0 * vf_coef / b)
            g_h2 = g_out * wo  # P = 1: an outer product
        g_a2 = torch.ops.aten.tanh_backward(g_h2, h2).to(dtype)  # (b, Hd)
        g_a1 = torch.ops.aten.tanh_backward(torch.mm(g_a2, st.w2a_h1[i]), bufs.z_h1[i])  # (b, Hd)
        torch.mm(bufs.xa_t, g_a1, out=st.g1[i])
        torch.mm(g_a2.t(), z, out=st.g2[i])
        g_out_t = g_out.t()
        torch.mm(g_out_t, h2, out=st.gwo[i])
        torch.sum(g_out_t, 1, out=st.gbo[i])
    if policy is None:
        return torch.stack(value_losses), None
    return _stats(policy, value_losses, log_std, clip_eps, ent_coef, vf_coef), g_log_std


class FusedPPOStep:
    """Runs `fused_loss_and_grads` (float32) or `fused_loss_and_grads_lowp` (bfloat16) on an
    `ActorCritic` and sets every parameter's ``.grad``.

    The modules keep their float32 parameters (the master weights the optimisers update); this object
    holds the stacked (and low-precision) copies of the layers the kernels read, refreshed in one
    operation per minibatch. In low precision the hidden layers' gradients come back in the matmul dtype
    and one more operation casts them into float32 gradient tensors; those, and the input buffers,
    belong to this object and are reused: every ``.grad`` it sets is overwritten by the next call.

    Args:
        model: the networks.
        matmul_dtype: dtype of the hidden layers' matmuls (torch.float32 or torch.bfloat16).
        clip_eps, ent_coef, vf_coef, mean_bound, mean_bound_coef: PPO's constants (`PPOConfig`).
        compile: torch.compile the loss-and-gradient function (one shape; a last minibatch of another
            size runs eager). Inductor cannot lower oneDNN's post-op call, so compiling turns
            ``epilogues`` off (and measured slower than eager in low precision).
        epilogues: low precision only: oneDNN's fused tanh on the first layer (None: where
            `mkldnn_epilogues_available`).
        nets: the networks this step computes: 'all' (default), or one share of an update split over
            two threads (`curiofly.algos.ppo_split`): 'policy' (its statistics (5,), its gradients and
            the log-std's) or 'values' (the value heads: their losses (H,) and gradients). The loss is
            a sum of per-network terms, so the shares' gradients are those of 'all'. A share runs
            `fused_loss_and_grads_lowp`'s form in float32 too (its buffers and folded biases).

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
        epilogues: bool | None = None,
        nets: Literal["all", "policy", "values"] = "all",
        mean_bound: float = 1.0,
        mean_bound_coef: float = 0.0,
    ) -> None:
        heads = [model.value] + ([model.value_int] if model.value_int is not None else [])
        if nets not in ("all", "policy", "values"):
            raise ValueError(f"FusedPPOStep nets must be 'all', 'policy' or 'values', got {nets!r}")
        with_policy = nets != "values"
        nets_ = {"all": [model.policy, *heads], "policy": [model.policy], "values": heads}[nets]
        self.model = model
        self.params = [p for net in nets_ for p in net.parameters()]  # W1, b1, W2, b2, Wo, bo of each
        self.upper_params = [p for net in nets_ for p in
                             (net.second.weight, net.second.bias, net.out.weight, net.out.bias)]  # fmt: skip
        self._lower_dtype = matmul_dtype != torch.float32 or nets != "all"  # (the buffered kernel)
        self.epilogues = False  # the bf16 step's fused tanh (set by _init_lowp)
        fn: Callable[..., Any]
        split, hidden = model.policy.split, nets_[0].first.weight.shape[0]
        first = [net.first for net in nets_]
        if self._lower_dtype:
            self._init_lowp(nets_, matmul_dtype, epilogues, compile)
            fn = fused_loss_and_grads_lowp
            self.consts: tuple = (split, model.obs_dim, model.act_dim, float(clip_eps), float(ent_coef),
                                  float(vf_coef), float(mean_bound), float(mean_bound_coef),
                                  model.state_log_std, float(model.state_log_std_range), self.epilogues,
                                  with_policy)  # fmt: skip
        else:
            self.w1 = torch.cat([layer.weight.detach() for layer in first])  # (K Hd, S) stacked copy
            self.b1 = torch.cat([layer.bias.detach() for layer in first])  # (K Hd,)
            self._src = [t for layer in first for t in (layer.weight, layer.bias)]
            self._dst = [
                t for pair in zip(self.w1.split(hidden), self.b1.split(hidden), strict=True) for t in pair
            ]
            fn = fused_loss_and_grads
            self.consts = (split, model.act_dim, float(clip_eps), float(ent_coef), float(vf_coef),
                           float(mean_bound), float(mean_bound_coef), model.state_log_std,
                           float(model.state_log_std_range))  # fmt: skip
        self._fn: Callable[..., Any] = fn
        if nets != "all":
            _scripted_steps()  # built here, on the thread that builds the step, before any share runs
        self._compiled = torch.compile(fn, dynamic=False) if compile else None
        self._compiled_rows: int | None = None

    @classmethod
    def for_config(
        cls,
        model: ActorCritic,
        matmul_dtype: torch.dtype,
        cfg: PPOConfig,
        compile: bool = False,
        nets: Literal["all", "policy", "values"] = "all",
    ) -> FusedPPOStep:
        """The step of ``cfg``'s loss constants (clip, entropy, value and mean-bound coefficients)."""
        return cls(model, matmul_dtype, cfg.clip_eps, cfg.ent_coef, cfg.vf_coef, compile=compile, nets=nets,
                   mean_bound=cfg.mean_bound, mean_bound_coef=cfg.mean_bound_coef)  # fmt: skip

    def _init_lowp(self, nets: list, dtype: torch.dtype, epilogues: bool | None, compile: bool) -> None:
        model = self.model
        device = model.log_std.device
        if epilogues is None:
            epilogues = mkldnn_epilogues_available(device) and not compile
        self.epilogues = bool(epilogues)
        split, obs_dim = model.policy.split, model.obs_dim
        hidden, k = nets[0].first.weight.shape[0], len(nets)
        self._fa = -(-(split + 1) // 8) * 8  # [x1 | 1 | zero padding], a multiple of 8 wide
        self._fz = -(-(hidden + obs_dim - split + 1) // 8) * 8  # [h1 | x2 | 1 | zero padding]
        w1a = torch.zeros(k * hidden, self._fa, dtype=dtype, device=device)
        w2a = [torch.zeros(hidden, self._fz, dtype=dtype, device=device) for _ in nets]
        g1 = [torch.empty(self._fa, hidden, dtype=dtype, device=device) for _ in nets]
        g2 = [torch.empty(hidden, self._fz, dtype=dtype, device=device) for _ in nets]
        outs = [(net.out.weight, net.out.weight.t(), net.out.bias) for net in nets]
        self._state = LowpState(
            w1a=w1a,
            w2a_t=[w.t() for w in w2a],
            w2a_h1=[w[:, :hidden] for w in w2a],
            outs=outs,
            g1=g1,
            g2=g2,
            gwo=[torch.empty_like(net.out.weight) for net in nets],
            gbo=[torch.empty_like(net.out.bias) for net in nets],
        )
        self._src, self._dst = [], []
        self._grad_src: list[Tensor] = []  # views of g1, g2 -> the float32 .grad of W1, b1, W2, b2
        grads: list[Tensor] = []
        width2 = hidden + obs_dim - split
        for i, net in enumerate(nets):
            rows = slice(i * hidden, (i + 1) * hidden)
            w1, b1, w2, b2 = net.first.weight, net.first.bias, net.second.weight, net.second.bias
            self._src += [w1, b1, w2, b2]
            self._dst += [w1a[rows, :split], w1a[rows, split], w2a[i][:, :width2], w2a[i][:, width2]]
            self._grad_src += [g1[i][:split].t(), g1[i][split], g2[i][:, :width2], g2[i][:, width2]]
            grads += [torch.zeros_like(p, memory_format=torch.contiguous_format) for p in (w1, b1, w2, b2)]
            grads += [self._state.gwo[i], self._state.gbo[i]]
        self._grads = grads[:]  # per network W1, b1, W2, b2, Wo, bo: what .grad is set to
        self._grad_dst = [g for j, g in enumerate(grads) if j % 6 < 4]
        self._bufs: dict[int, LowpBuffers] = {}

    def _buffers(self, rows: int) -> LowpBuffers:
        """`fused_loss_and_grads_lowp`'s input buffers and their views for ``rows`` rows."""
        bufs = self._bufs.get(rows)
        if bufs is None:
            split, obs_dim = self.model.policy.split, self.model.obs_dim
            st = self._state
            k, hidden = len(st.outs), st.w2a_h1[0].shape[0]
            xa = st.w1a.new_zeros(rows, self._fa)
            xa[:, split] = 1.0
            zs = st.w1a.new_zeros(k, rows, self._fz)
            zs[:, :, hidden + obs_dim - split] = 1.0
            bufs = LowpBuffers(
                xa=xa,
                xa_x1=xa[:, :split],
                xa_t=xa.t(),
                zs_h1=zs[:, :, :hidden],
                zs_x2=zs[:, :, hidden : hidden + obs_dim - split],
                z=list(zs.unbind(0)),
                z_h1=[z[:, :hidden] for z in zs.unbind(0)],
            )
            self._bufs[rows] = bufs
        return bufs

    def grad_of(self, param: Tensor) -> Tensor:
        """The float32 tensor a call writes ``param``'s gradient to (low precision only; not the
        log-std's, which the kernel returns)."""
        for p, g in zip(self.params, self._grads, strict=True):
            if p is param:
                return g
        raise KeyError("FusedPPOStep.grad_of: not a parameter of this step's networks")

    @torch.no_grad()
    def steps(
        self,
        packed: Tensor,
        picks: list[Tensor],
        log_std_grad: Tensor | None,
        max_norm: float,
        adam: list[AdamTensors],
        hyper: list[AdamHyper],
    ) -> tuple[Tensor, Tensor]:
        """Every minibatch step of an update in one TorchScript call (`fused_steps_lowp`: its arguments,
        its return). Leaves each parameter's ``.grad`` at its last minibatch's gradient, as calls do."""
        if not self._lower_dtype:
            raise ValueError("FusedPPOStep.steps needs the buffered kernel (nets != 'all' or bfloat16)")
        log_std = self.model.log_std
        clipped = self._grads + ([] if log_std_grad is None else [log_std_grad])
        bufs, bufs_last = self._buffers(picks[0].shape[0]), self._buffers(picks[-1].shape[0])
        out = _scripted_steps()(
            packed, picks, bufs, bufs_last, self._state, self._src, self._dst, self._grad_src, self._grad_dst,
            log_std.detach(), log_std_grad, clipped, max_norm, adam, hyper, *self.consts,
        )  # fmt: skip
        for param, grad in zip(self.params, self._grads, strict=True):
            param.grad = grad
        if log_std_grad is not None and isinstance(log_std, nn.Parameter):
            log_std.grad = log_std_grad
        return out

    @torch.no_grad()
    def __call__(self, rows: Tensor) -> Tensor:
        """One minibatch (b, F); returns the (5 + H,) statistics of `ppo_loss` and sets the ``.grad``s."""
        torch._foreach_copy_(self._dst, self._src)  # 1 op: float32 masters -> stacked / bf16 copies
        fn: Callable[..., Any] = self._fn
        if self._compiled is not None:
            if self._compiled_rows is None:
                self._compiled_rows = rows.shape[0]
            if rows.shape[0] == self._compiled_rows:
                fn = self._compiled  # type: ignore[assignment]
        log_std = self.model.log_std
        if self._lower_dtype:
            stats, g_log_std = fn(rows, self._buffers(rows.shape[0]), self._state, log_std, *self.consts)
            torch._foreach_copy_(self._grad_dst, self._grad_src)  # 1 op: the matmul dtype -> float32
            grads = self._grads
        else:
            up = self.upper_params
            nets = [(up[j], up[j + 1], up[j + 2], up[j + 3]) for j in range(0, len(up), 4)]
            stats, grads, g_log_std = fn(rows, self.w1, self.b1, nets, log_std, *self.consts)
        for param, grad in zip(self.params, grads, strict=True):
            param.grad = grad
        if g_log_std is not None and isinstance(log_std, nn.Parameter):
            log_std.grad = g_log_std
        return stats
