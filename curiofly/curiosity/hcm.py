"""HCM: the paper's High-level Curiosity Module behind the run loop's curiosity interface (SPEC §7).

Per rollout the module sees a (T, N) block of new steps. It prepends each copy's last C steps of the
previous rollouts (the carry) and scores every centre whose 2n-step window ends inside the new block, so
over successive rollouts each step is a centre exactly once: the centres of a block's last n - 1 steps
are scored with the next block, when their future has arrived.

At each valid centre, all 2K sub-modules give a bonus; their mean (x alpha) is spread over the centre's
neighbours with the kernel kappa^|x| / n, |x| < n, as one 1-D convolution. Without crossing episodes, a
valid window lies inside one episode and so does its spread.

The bonus of step t is complete once step t + 2n - 2 has been seen (`lookahead` L: the last centre that
reaches t is t + n - 1). With ``complete_bonus`` (default) the carry is C = 2n - 1 + L steps, with the
bonuses of the centres already scored, and `intrinsic_reward` returns r_int for the T steps ending L
steps before the block's end -- the previous block's last L steps and this block's first T - L --, all
complete; the run loop holds those L steps over to the next update. Without it, C = 2n - 1 and the
block's own steps are returned, the last ones short of their future centres' bonus. Windows that would
cross an episode end, or reach into the empty carry of the first rollout, are masked out.

This module is the synchronous algorithm: `update` trains on the run loop's thread. The background
modes of ``HCMConfig.background_training`` ('exact', 'overlap') live in `curiofly.curiosity.background`,
whose `BackgroundTraining` wraps an HCM (`make_curiosity` does so) through its hooks: `training_due`,
`train_now`, `buffer_entries` / `store` (``observe`` in two halves), `update_metrics`, `buffer_metrics`
and `scoring_nets`. HCM's networks written plainly, one member at a time:
`curiofly.curiosity.hcm_reference`.

>>> import torch
>>> from curiofly.curiosity.base import CuriosityBlock
>>> cfg = HCMConfig(segment_length=4, ensemble_size=2, hidden=16, buffer_size=64, batch_size=8,
...                 train_steps=1)
>>> hcm = HCM(cfg, obs_dim=38, act_dim=4, num_envs=2, device="cpu", seed=0)
>>> T, N = 20, 2
>>> block = CuriosityBlock(torch.rand(T, N, 38), torch.rand(T, N, 4), torch.rand(T, N, 38),
...                        torch.rand(T, N), torch.zeros(T, N, dtype=torch.bool),
...                        torch.zeros(T, N, dtype=torch.bool))
>>> hcm.lookahead  # r_int is returned for the block's steps shifted back by 2n - 2
6
>>> hcm.intrinsic_reward(block).shape
torch.Size([20, 2])
>>> hcm.observe(block); len(hcm.buffer)  # first rollout: centres 4 ... 16 of each copy
26
>>> sorted(k for k in hcm.update(0) if k.startswith("train"))[:2]
['train_forward_loss_a', 'train_forward_loss_b']
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import torch
from torch import Tensor

from curiofly.curiosity._common import (
    Stopwatch,
    autocast,
    derived_generator,
    fused_adam_supported,
    resolve_compute_dtype,
)
from curiofly.curiosity.base import CuriosityBlock
from curiofly.curiosity.buffer import SegmentBuffer
from curiofly.curiosity.config import HCMConfig
from curiofly.curiosity.ensemble import clip_grad_norm_per_member
from curiofly.curiosity.hcm_nets import HCMNetworks, SubmoduleLosses
from curiofly.curiosity.scheduled import ScheduledModule
from curiofly.curiosity.segments import (
    covered_steps,
    curiosity_states,
    gather_windows,
    spread,
    spread_kernel,
    valid_centres,
)

__all__ = ["HCM", "HCMBonus"]

_NAN = float("nan")


class _Sequence(NamedTuple):
    """Carry + block, time-major, S = carry length + T steps."""

    rows: Tensor  # (S, N, D + 2) curiosity state, Γ's per-step value, 1
    ends: Tensor  # (S, N) bool, an episode ended at the step
    present: Tensor  # (S, N) bool, real data (False in the carry before the first rollout)
    centre: Tensor  # (S, N) float32 bonus of the step as a centre (0 if not one, or not scored yet)


class HCMBonus(NamedTuple):
    """Bonuses at a batch of centres, before the spread; each (M,) float32."""

    total: Tensor  # r_curiosity: alpha x ensemble mean (or first-network mean)
    a: Tensor  # mean over the K members of A of their bonus
    b: Tensor  # mean over the K members of B of their bonus
    inverse_a: Tensor  # member-mean L_I of A
    forward_a: Tensor  # member-mean L_F of A
    inverse_b: Tensor
    forward_b: Tensor


class HCM(ScheduledModule):
    """PPO+HCM's curiosity: 5 + 5 segment predictors, a 65536-segment FIFO, its own Adam.

    Args:
        config: HCM settings.
        obs_dim: O, entries per observation (must cover ``config.state_indices``).
        act_dim: A (unused: HCM's "action" is F_WP; kept for the common factory signature).
        num_envs: N parallel copies of every block.
        device: where networks, buffer and computations live.
        seed: seeds the initial weights and the minibatch draws.
        train_threads: 1, or 2 to compute A's losses, backward and clip on a worker thread while the
            calling thread does B's (the same arithmetic: the kinds share no computation).

    It trains in `update`, whatever ``config.background_training`` says: that setting is
    `make_curiosity`'s, which wraps the module in `BackgroundTraining` for 'exact' and 'overlap'.
    """

    train_keys = (
        "train_inverse_loss_a",
        "train_forward_loss_a",
        "train_inverse_loss_b",
        "train_forward_loss_b",
    )
    """The metrics `train_now` returns."""

    def __init__(
        self,
        config: HCMConfig,
        obs_dim: int,
        act_dim: int,
        num_envs: int,
        device: str | torch.device,
        seed: int,
        train_threads: int = 1,
    ):
        if train_threads not in (1, 2):
            raise ValueError(f"HCM train_threads must be 1 or 2, got {train_threads!r}")
        if max(config.state_indices) >= obs_dim:
            raise ValueError(
                f"HCMConfig.state_indices {config.state_indices} need obs_dim > {max(config.state_indices)}, "
                f"got obs_dim={obs_dim}"
            )
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.config = config
        self.num_envs = num_envs
        self.device = torch.device(device)
        self.compute_dtype = resolve_compute_dtype(config.compute_dtype, self.device)
        """'float32' or 'bfloat16', as resolved from config.compute_dtype on this device."""
        cfg = config
        init = torch.Generator().manual_seed(seed)
        self.nets = HCMNetworks(
            cfg.ensemble_size,
            cfg.segment_length,
            cfg.state_dim,
            cfg.feature_channels,
            cfg.hidden,
            generator=init,
        ).to(self.device)
        fused = fused_adam_supported(self.device)
        self.optimiser = torch.optim.Adam(self.nets.parameters(), lr=cfg.learning_rate, fused=fused)
        self.generator = derived_generator(init, self.device)
        self.buffer = SegmentBuffer(
            cfg.buffer_size, cfg.window, cfg.state_dim + 2, self.device, initial_rows=4 * cfg.window
        )
        self.kernel = spread_kernel(cfg.segment_length, cfg.kappa, cfg.spread_divide_by_n).to(self.device)
        length = cfg.carry_length
        self._carry = _Sequence(
            torch.zeros(length, num_envs, cfg.state_dim + 2, device=self.device),
            torch.zeros(length, num_envs, dtype=torch.bool, device=self.device),
            torch.zeros(length, num_envs, dtype=torch.bool, device=self.device),
            torch.zeros(length, num_envs, device=self.device),
        )
        self._scored: Tensor | None = None  # (S, N) centre bonuses of the block last scored, for observe
        self.updates_trained = 0
        self.scoring_nets = self.nets
        """The networks the bonus is computed with: `nets` itself (BackgroundTraining's 'overlap' mode
        puts a frozen copy here while a training updates `nets`)."""
        self._clock = Stopwatch(self.device)
        self._block_metrics: dict[str, float] = {}
        self.train_threads = train_threads
        self._kind_worker = ThreadPoolExecutor(1, "hcm-kind-a") if train_threads == 2 else None
        self._core_lent = threading.Event()  # a training may use the worker; cleared by lend_caller_core
        self._core_lent.set()

    @property
    def lookahead(self) -> int:
        """L: r_int is returned for the block's steps shifted back by this many (see the module doc)."""
        return self.config.lookahead

    def _new_windows(self, valid: Tensor) -> Tensor:
        """``valid`` (S - 2n + 1, N) restricted to the windows that end in the new block: the first
        C - (2n - 1) = L window starts were scored with an earlier block."""
        scored = self.lookahead
        if scored > 0:
            valid = valid.clone()
            valid[:scored] = False
        return valid

    # ----------------------------------------------------------------------------------------- bonus

    def segment_bonus(self, back: Tensor, fwd: Tensor) -> HCMBonus:
        """Bonuses of segments given as stored rows, ζ_back's and ζ_fwd's (M, n, D + 2) each; no grad."""
        cfg = self.config
        with torch.no_grad(), autocast(self.device, self.compute_dtype):  # (1, M, ...): shared by all
            la, lb = self.scoring_nets.losses(back.unsqueeze(0), fwd.unsqueeze(0), cfg.reward_offset)
        ba, bb = self._bonus(la), self._bonus(lb)  # (K, M)
        if cfg.ensemble_average == "all":
            total = torch.cat([ba, bb]).mean(0)
        else:
            total = 0.5 * (ba[0] + bb[0])
        return HCMBonus(
            cfg.alpha * total,
            ba.mean(0),
            bb.mean(0),
            la.inverse.mean(0),
            la.forward.mean(0),
            lb.inverse.mean(0),
            lb.forward.mean(0),
        )

    def _bonus(self, losses: SubmoduleLosses) -> Tensor:
        beta = self.config.beta
        if self.config.bonus_form == "paper":
            return (1.0 - beta) * losses.inverse + beta * losses.forward
        return losses.inverse + losses.forward

    def _sequence(self, block: CuriosityBlock) -> _Sequence:
        """Carry + block rows, episode ends and presence, (S, N, ...)."""
        cfg = self.config
        states = curiosity_states(block.obs, cfg.state_indices, cfg.round_decimals)  # (T, N, D)
        gamma = block.rewards.float()
        if cfg.reward_segment_scale != 1.0:
            gamma = gamma * cfg.reward_segment_scale
        if cfg.reward_segment == "code":
            gamma = gamma * block.terminated.float()  # the authors' Γ: episode-end rewards only
        rows = torch.cat(
            [states, gamma.unsqueeze(-1), torch.ones_like(gamma).unsqueeze(-1)], -1
        )  # (T, N, D + 2)
        ends = block.terminated | block.truncated
        present = torch.ones_like(ends)
        if rows.shape[1] != self.num_envs:
            raise ValueError(f"block has {rows.shape[1]} copies, HCM was built for num_envs={self.num_envs}")
        carry = self._carry
        return _Sequence(
            torch.cat([carry.rows, rows]),
            torch.cat([carry.ends, ends]),
            torch.cat([carry.present, present]),
            torch.cat([carry.centre, rows.new_zeros(rows.shape[:2])]),
        )

    def intrinsic_reward(self, block: CuriosityBlock) -> Tensor:
        """r_int (T, N) of the T steps ending `lookahead` steps before the block's end (zeros for steps
        before the first block): the spread bonuses of all valid centres.

        The block is not stored (`observe` does that, after this call).
        """
        self._clock.start("reward")
        cfg = self.config
        n = cfg.segment_length
        seq = self._sequence(block)
        valid = self._new_windows(valid_centres(seq.present, seq.ends, n, cfg.cross_episodes))
        start, copies = valid.nonzero(as_tuple=True)  # (S - 2n + 1, N) window starts: centre = start + n
        sequence = seq.rows.transpose(0, 1).contiguous()  # (N, S, D + 2)
        centre = seq.centre  # (S, N): the carried centres' bonuses, zeros elsewhere
        parts: list[HCMBonus] = []
        for lo in range(0, start.numel(), cfg.inference_chunk):
            hi = lo + cfg.inference_chunk
            c, t0 = copies[lo:hi], start[lo:hi]
            bonus = self.segment_bonus(
                gather_windows(sequence, c, t0, n), gather_windows(sequence, c, t0 + n, n)
            )
            centre[start[lo:hi] + n, copies[lo:hi]] = bonus.total
            parts.append(bonus)
        self._scored = centre
        first = cfg.carry_length - self.lookahead  # 2n - 1 with a carry, else 0
        r_int = spread(centre, self.kernel)[first : first + block.rewards.shape[0]]  # (T, N)
        self._record_block(r_int, parts, start.numel())
        self._clock.stop("reward")
        return r_int

    def _record_block(self, r_int: Tensor, parts: list[HCMBonus], centres: int) -> None:
        stats: dict[str, float] = {
            "r_int_mean": float(r_int.mean()),
            "r_int_max": float(r_int.max()) if r_int.numel() else _NAN,
            "centre_fraction": centres / max(r_int.numel(), 1),
            "rewarded_fraction": float((r_int > 0).float().mean()),
        }
        if parts:
            joined = HCMBonus(*(torch.cat(x) for x in zip(*parts, strict=True)))
            for name, values in (("a", joined.a), ("b", joined.b)):
                stats[f"bonus_{name}_mean"] = float(values.mean())
                stats[f"bonus_{name}_max"] = float(values.max())
            stats["inverse_loss_a"] = float(joined.inverse_a.mean())
            stats["forward_loss_a"] = float(joined.forward_a.mean())
            stats["inverse_loss_b"] = float(joined.inverse_b.mean())
            stats["forward_loss_b"] = float(joined.forward_b.mean())
        else:
            for key in ("bonus_a_mean", "bonus_a_max", "bonus_b_mean", "bonus_b_max"):
                stats[key] = _NAN
            for key in ("inverse_loss_a", "forward_loss_a", "inverse_loss_b", "forward_loss_b"):
                stats[key] = _NAN
        self._block_metrics = stats

    # -------------------------------------------------------------------------------------- observe

    def buffer_entries(self, block: CuriosityBlock) -> tuple[Tensor, ...] | None:
        """The block's new segments as `SegmentBuffer.add` takes them, (rows, starts), or None if it has
        none; keeps the carry for the next block. The FIFO is not touched (`store` does that)."""
        self._clock.start("observe")
        cfg = self.config
        seq = self._sequence(block)
        s = seq.ends.shape[0]
        valid = valid_centres(seq.present, seq.ends, cfg.segment_length, cfg.cross_episodes)
        valid = self._new_windows(valid)
        if self._scored is not None and self._scored.shape == seq.centre.shape:  # scored by intrinsic_reward
            seq = seq._replace(centre=self._scored)
        self._scored = None
        entries: tuple[Tensor, ...] | None = None
        if valid.numel():
            covered = covered_steps(valid, cfg.segment_length).t()  # (N, S), copy-major
            rows = seq.rows.transpose(0, 1)[covered]  # (R, D + 2) the needed steps, copy by copy
            position = covered.flatten().long().cumsum(0) - 1  # (N S,) row of each covered step
            copy_index, start = valid.t().nonzero(as_tuple=True)  # copy-major: increasing rows
            entries = (rows, position[copy_index * s + start])
        length = cfg.carry_length
        self._carry = _Sequence(*(x[s - length :] for x in seq))
        self._clock.stop("observe")
        return entries

    def store(self, entries: tuple[Tensor, ...]) -> None:
        """Add what `buffer_entries` returned to the FIFO."""
        self._clock.start("observe")
        rows, starts = entries
        self.buffer.add(rows, starts)
        self._clock.stop("observe")

    # --------------------------------------------------------------------------------------- update

    def buffer_metrics(self, held: Sequence[tuple[Tensor, ...]] = ()) -> dict[str, float]:
        """The FIFO's fill, with ``held`` entries (`buffer_entries` not stored yet) counted as if stored."""
        segments = len(self.buffer) + sum(starts.numel() for _, starts in held)
        return {
            "buffer_segments": float(min(self.buffer.capacity, segments)),
            "buffer_rows": float(self.buffer.stored_rows + sum(rows.shape[0] for rows, _ in held)),
        }

    def train_now(self) -> dict[str, float]:
        """One scheduled training: train_steps Adam steps on each of the 2K networks, member k of A and
        of B on a shared minibatch, the K members on their own; returns the mean losses (`train_keys`).

        It reads the FIFO and changes `nets`, the optimiser and the minibatch generator only, so it may
        run in another thread while the bonus is computed with another `scoring_nets` and new entries
        are held back (`curiofly.curiosity.background`)."""
        params = self.nets.kind_parameters()
        with torch.enable_grad():  # a thread starts with grad on, but update() may run under no_grad
            return self._train_steps(params)

    def _train_steps(self, params: dict[str, list[torch.nn.Parameter]]) -> dict[str, float]:
        cfg = self.config
        sums = torch.zeros(4, device=self.device)
        batch = self._minibatch() if cfg.train_steps else None
        for step in range(cfg.train_steps):
            assert batch is not None
            back, fwd = batch
            more = step + 1 < cfg.train_steps
            self.optimiser.zero_grad(set_to_none=True)
            # Split: A (the larger) on the worker while B and the next draw run here; the same operations.
            worker = self._kind_worker if self._core_lent.is_set() else None
            if worker is not None:
                future = worker.submit(self._kind_step, "a", back, fwd, params["a"])
            else:
                step_a = self._kind_step("a", back, fwd, params["a"])
            step_b = self._kind_step("b", back, fwd, params["b"])
            batch = self._minibatch() if more else None  # the draws do not depend on the weights
            if worker is not None:
                step_a = future.result()
            self.optimiser.step()
            sums += torch.cat([step_a, step_b])
        means = (sums / cfg.train_steps).tolist()
        return dict(zip(self.train_keys, means, strict=True))

    def lend_caller_core(self, lent: bool) -> None:
        """With ``train_threads`` 2, a training in a background thread splits its steps only while the
        run loop's thread waits for it (``lent``); otherwise the worker would take the core the run loop
        computes on. Both ways give the same numbers, so this changes only the speed."""
        if lent:
            self._core_lent.set()
        else:
            self._core_lent.clear()

    def _minibatch(self) -> tuple[Tensor, Tensor]:
        """ζ_back's and ζ_fwd's rows of a fresh minibatch per member, (K, B, n, D + 2) each."""
        cfg = self.config
        n = cfg.segment_length
        slots = self.buffer.sample_slots((cfg.ensemble_size, cfg.batch_size), self.generator)  # (K, B)
        return self.buffer.windows(slots, 0, n), self.buffer.windows(slots, n, n)

    def _kind_step(self, kind: str, back: Tensor, fwd: Tensor, params: list[torch.nn.Parameter]) -> Tensor:
        """One kind's ('a' or 'b') losses on a minibatch, their backward and `_clip`. The kinds share no
        computation, so the two may run on two threads (autocast and grad mode are per thread, so both
        are set here)."""
        with torch.enable_grad():
            with autocast(self.device, self.compute_dtype):
                if kind == "a":
                    losses = self.nets.losses_a(back, fwd)
                else:
                    losses = self.nets.losses_b(back, fwd, self.config.reward_offset)
            self._training_loss(losses).backward()
        return self._clip(losses, params)

    def _training_loss(self, losses: SubmoduleLosses) -> Tensor:
        """Σ over the members of the minibatch mean of (1 - β) L_I + β L_F."""
        beta = self.config.beta
        return ((1.0 - beta) * losses.inverse + beta * losses.forward).mean(1).sum()

    def _clip(self, losses: SubmoduleLosses, params: list[torch.nn.Parameter]) -> Tensor:
        """Clip one kind's gradients per member; returns its mean (L_I, L_F), detached."""
        clip_grad_norm_per_member(params, self.config.grad_clip)
        return torch.stack([losses.inverse.mean(), losses.forward.mean()]).detach()

    # ---------------------------------------------------------------------------------- checkpoints

    def state_dict(self) -> dict[str, Any]:
        """Networks, optimiser, buffer, carry, generator and counters."""
        return {
            "kind": "hcm",
            "nets": self.nets.state_dict(),
            "optimiser": self.optimiser.state_dict(),
            "buffer": self.buffer.state_dict(),
            "carry": {name: value.clone() for name, value in self._carry._asdict().items()},
            "generator": self.generator.get_state(),
            "updates_trained": self.updates_trained,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what `state_dict` returned (same config, obs layout and num_envs)."""
        if state.get("kind") != "hcm":
            raise ValueError(f"not an HCM state (kind={state.get('kind')!r})")
        carry = state["carry"]
        if carry["rows"].shape != self._carry.rows.shape:
            raise ValueError(
                f"HCM carry shape {tuple(carry['rows'].shape)} does not match "
                f"{tuple(self._carry.rows.shape)}: segment_length, carry_over and num_envs must match"
            )
        self.nets.load_state_dict(state["nets"])
        self.optimiser.load_state_dict(state["optimiser"])
        self.buffer.load_state_dict(state["buffer"])
        self._carry = _Sequence(*(carry[name].to(self.device) for name in _Sequence._fields))
        self.generator.set_state(state["generator"])
        self.updates_trained = int(state["updates_trained"])
