"""ICM (Pathak et al. 2017) for continuous actions: the PPO+ICM baseline (SPEC §6).

Networks (the authors' sizes, hidden = 128):

- encoder φ: ``encoder_layers`` x (Linear + ReLU) on the (rounded) raw observation; the paper's variant
  shares it between s_t and s_{t+1}, the authors' variant has a second, unshared one for s_{t+1};
- inverse g(φ(s_t), φ(s_{t+1})) -> â_t: Linear(2 h -> h) + ReLU, Linear(h -> A); L_I = ½ mean (â - a)²;
- forward f(φ(s_t), a_t) -> φ̂(s_{t+1}): Linear(h + A -> h) + ReLU; L_F = ½ mean (φ̂ - φ(s_{t+1}))²,
  plus, in the authors' variant, ½ mean of the error of a decoder Linear(h -> O) + ReLU of φ̂ against
  s_{t+1};
- training loss (1 - beta) L_I + beta L_F; bonus eta x L_F ('mean_squared') or eta / 2 ‖φ̂ - φ‖ ('norm').

As in Pathak's and the authors' code, the forward loss also trains the encoder of s_{t+1}.

>>> import torch
>>> from curiofly.curiosity.base import CuriosityBlock
>>> icm = ICM(ICMConfig(batch_size=8, train_steps=1), obs_dim=38, act_dim=4, num_envs=2, device="cpu",
...           seed=0)
>>> block = CuriosityBlock(torch.rand(5, 2, 38), torch.rand(5, 2, 4), torch.rand(5, 2, 38),
...                        torch.rand(5, 2), torch.zeros(5, 2, dtype=torch.bool),
...                        torch.zeros(5, 2, dtype=torch.bool))
>>> icm.intrinsic_reward(block).shape
torch.Size([5, 2])
>>> icm.observe(block); len(icm.buffer)
10
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import torch
from torch import Tensor, nn

from curiofly.curiosity._common import (
    Stopwatch,
    autocast,
    derived_generator,
    fused_adam_supported,
    resolve_compute_dtype,
)
from curiofly.curiosity.base import CuriosityBlock
from curiofly.curiosity.buffer import TransitionBuffer
from curiofly.curiosity.config import ICMConfig
from curiofly.curiosity.scheduled import ScheduledModule

__all__ = ["ICM", "ICMLosses", "ICMNetwork"]

_NAN = float("nan")


class ICMLosses(NamedTuple):
    """Per-transition losses and bonus; each (B,) float32."""

    inverse: Tensor  # L_I
    forward: Tensor  # L_F (reconstruction included in the authors' variant)
    bonus: Tensor  # r_int


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers)


def _init_linears_(module: nn.Module, generator: torch.Generator) -> None:
    """nn.Linear's default init (uniform in ±1/sqrt(fan_in)), drawn from ``generator``, not the global RNG."""
    for layer in module.modules():
        if isinstance(layer, nn.Linear):
            bound = 1.0 / layer.in_features**0.5
            for p in (layer.weight, layer.bias):
                with torch.no_grad():
                    p.copy_((torch.rand(p.shape, generator=generator) * 2.0 - 1.0) * bound)


class ICMNetwork(nn.Module):
    """Encoder(s), inverse and forward model (and the authors' decoder) of one ICM."""

    def __init__(self, config: ICMConfig, obs_dim: int, act_dim: int):
        super().__init__()
        h = config.hidden
        self.config = config
        self.encoder = _mlp([obs_dim] + [h] * config.encoder_layers)
        authors = config.variant == "authors"
        self.next_encoder = _mlp([obs_dim] + [h] * config.encoder_layers) if authors else None
        self.inverse = nn.Sequential(nn.Linear(2 * h, h), nn.ReLU(), nn.Linear(h, act_dim))
        self.forward_model = nn.Sequential(nn.Linear(h + act_dim, h), nn.ReLU())
        self.decoder = _mlp([h, obs_dim]) if authors else None

    def losses(self, obs: Tensor, action: Tensor, next_obs: Tensor) -> ICMLosses:
        """(B, O), (B, A), (B, O) -> per-transition L_I, L_F and bonus."""
        cfg = self.config
        phi = self.encoder(obs)
        phi_next = (self.next_encoder or self.encoder)(next_obs)
        action_hat = self.inverse(torch.cat([phi, phi_next], -1))
        phi_hat = self.forward_model(torch.cat([phi, action.to(phi)], -1))
        err = phi_hat.float() - phi_next.float()  # (B, h)
        inverse = 0.5 * (action_hat.float() - action.float()).pow(2).mean(-1)
        forward = 0.5 * err.pow(2).mean(-1)
        if self.decoder is not None:
            forward = forward + 0.5 * (self.decoder(phi_hat).float() - next_obs.float()).pow(2).mean(-1)
        if cfg.bonus_form == "mean_squared":
            bonus = cfg.eta * forward
        else:
            bonus = 0.5 * cfg.eta * err.norm(dim=-1)
        return ICMLosses(inverse, forward, bonus)


class ICM(ScheduledModule):
    """PPO+ICM's curiosity: one ICM, a FIFO of transitions, its own Adam.

    Args:
        config: ICM settings.
        obs_dim: O.
        act_dim: A.
        num_envs: N (ICM needs no per-copy state; kept for the common factory signature).
        device: where networks, buffer and computations live.
        seed: seeds the initial weights and the minibatch draws.

    It trains in `update`; `curiofly.curiosity.background.BackgroundTraining` can move that training
    into a thread, through the same hooks as HCM's (`training_due`, `train_now`, ...).
    """

    train_keys = ("train_inverse_loss", "train_forward_loss")
    """The metrics `train_now` returns."""

    def __init__(
        self,
        config: ICMConfig,
        obs_dim: int,
        act_dim: int,
        num_envs: int,
        device: str | torch.device,
        seed: int,
    ):
        self.config = config
        self.obs_dim = obs_dim
        self.act_dim = act_dim
        self.device = torch.device(device)
        self.compute_dtype = resolve_compute_dtype(config.compute_dtype, self.device)
        """'float32' or 'bfloat16', as resolved from config.compute_dtype on this device."""
        init = torch.Generator().manual_seed(seed)
        self.nets = ICMNetwork(config, obs_dim, act_dim)
        """The encoder(s), inverse and forward model (and decoder) that training updates."""
        _init_linears_(self.nets, init)
        self.nets.to(self.device)
        self.scoring_nets = self.nets
        """The networks the bonus is computed with: `nets` itself (BackgroundTraining's 'overlap' mode
        puts a frozen copy here while a training updates `nets`)."""
        fused = fused_adam_supported(self.device)
        self.optimiser = torch.optim.Adam(self.nets.parameters(), lr=config.learning_rate, fused=fused)
        self.generator = derived_generator(init, self.device)
        self.buffer = TransitionBuffer(config.buffer_size, 2 * obs_dim + act_dim, self.device)
        self.updates_trained = 0
        self._clock = Stopwatch(self.device)
        self._block_metrics: dict[str, float] = {}

    def _inputs(self, obs: Tensor, next_obs: Tensor) -> tuple[Tensor, Tensor]:
        rd = self.config.round_decimals
        obs, next_obs = obs.float(), next_obs.float()
        if rd is not None:
            obs, next_obs = torch.round(obs, decimals=rd), torch.round(next_obs, decimals=rd)
        return obs, next_obs

    def intrinsic_reward(self, block: CuriosityBlock) -> Tensor:
        """r_int,t = bonus of (s_t, a_t, s_{t+1}) for every step, (T, N) (no state changes)."""
        self._clock.start("reward")
        t, n = block.rewards.shape
        obs, next_obs = self._inputs(block.obs.reshape(t * n, -1), block.next_obs.reshape(t * n, -1))
        action = block.actions.reshape(t * n, -1).float()
        parts: list[ICMLosses] = []
        with torch.no_grad(), autocast(self.device, self.compute_dtype):
            for lo in range(0, t * n, self.config.inference_chunk):
                hi = lo + self.config.inference_chunk
                parts.append(self.scoring_nets.losses(obs[lo:hi], action[lo:hi], next_obs[lo:hi]))
        joined = ICMLosses(*(torch.cat(x) for x in zip(*parts, strict=True)))
        r_int = joined.bonus.reshape(t, n)
        self._block_metrics = {
            "r_int_mean": float(r_int.mean()),
            "r_int_max": float(r_int.max()),
            "inverse_loss": float(joined.inverse.mean()),
            "forward_loss": float(joined.forward.mean()),
            "rewarded_fraction": float((r_int > 0).float().mean()),
        }
        self._clock.stop("reward")
        return r_int

    def buffer_entries(self, block: CuriosityBlock) -> tuple[Tensor, ...]:
        """The block's T x N transition rows (s_t, a_t, s_{t+1}), as `TransitionBuffer.add` takes them."""
        self._clock.start("observe")
        t, n = block.rewards.shape
        obs, next_obs = self._inputs(block.obs.reshape(t * n, -1), block.next_obs.reshape(t * n, -1))
        rows = torch.cat([obs, block.actions.reshape(t * n, -1).float(), next_obs], -1)
        self._clock.stop("observe")
        return (rows,)

    def store(self, entries: tuple[Tensor, ...]) -> None:
        """Add what `buffer_entries` returned to the FIFO."""
        self._clock.start("observe")
        (rows,) = entries
        self.buffer.add(rows)
        self._clock.stop("observe")

    def buffer_metrics(self, held: Sequence[tuple[Tensor, ...]] = ()) -> dict[str, float]:
        """The FIFO's fill, with ``held`` entries (`buffer_entries` not stored yet) counted as if stored."""
        count = len(self.buffer) + sum(rows.shape[0] for (rows,) in held)
        return {"buffer_transitions": float(min(self.buffer.capacity, count))}

    def train_now(self) -> dict[str, float]:
        """One scheduled training: train_steps Adam steps; returns the mean losses (`train_keys`).

        It reads the FIFO and changes `nets`, the optimiser and the minibatch generator only."""
        with torch.enable_grad():  # a thread starts with grad on, but update() may run under no_grad
            return self._train_steps()

    def _train_steps(self) -> dict[str, float]:
        cfg = self.config
        o, a = self.obs_dim, self.act_dim
        params = list(self.nets.parameters())
        sums = torch.zeros(2, device=self.device)
        for _ in range(cfg.train_steps):
            rows = self.buffer.sample(cfg.batch_size, self.generator)
            with autocast(self.device, self.compute_dtype):
                losses = self.nets.losses(rows[:, :o], rows[:, o : o + a], rows[:, o + a :])
            loss = ((1.0 - cfg.beta) * losses.inverse + cfg.beta * losses.forward).mean()
            self.optimiser.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
            self.optimiser.step()
            sums += torch.stack([losses.inverse.mean(), losses.forward.mean()]).detach()
        inverse, forward = (sums / cfg.train_steps).tolist()
        return dict(zip(self.train_keys, (inverse, forward), strict=True))

    def state_dict(self) -> dict[str, Any]:
        """Network, optimiser, buffer contents and position, generator and counters."""
        return {
            "kind": "icm",
            "net": self.nets.state_dict(),
            "optimiser": self.optimiser.state_dict(),
            "buffer": self.buffer.state_dict(),
            "generator": self.generator.get_state(),
            "updates_trained": self.updates_trained,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what `state_dict` returned (same config and dimensions)."""
        if state.get("kind") != "icm":
            raise ValueError(f"not an ICM state (kind={state.get('kind')!r})")
        self.nets.load_state_dict(state["net"])
        self.optimiser.load_state_dict(state["optimiser"])
        self.buffer.load_state_dict(state["buffer"])
        self.generator.set_state(state["generator"])
        self.updates_trained = int(state["updates_trained"])
