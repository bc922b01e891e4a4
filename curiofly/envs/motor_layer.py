"""The authors' motor command layer between the policy and the motor model (SPEC §2).

action a in [-1, 1]^4 -> u = (a + 1) / 2 -> low-pass filter on sqrt(u) -> thrust command s^2 with
multiplicative Ornstein-Uhlenbeck noise -> rotor speed command clip(1000 t, 150, 800) rad/s.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from curiofly.config import MotorLayerConfig

__all__ = ["MotorLayer", "MotorLayerState", "motor_layer_step"]


class MotorLayerState(NamedTuple):
    """Per-copy state of the command layer; every field is (N, 4)."""

    filtered: Tensor  # s: low-passed sqrt(u)
    noise: Tensor  # n: Ornstein-Uhlenbeck motor noise
    command: Tensor  # u in [0, 1] of the last step (part of the observation)


class MotorLayer:
    """Maps policy actions to rotor speed commands, batched over N copies.

    The OU noise draws from its own ``torch.Generator`` so that the motor noise is reproducible from a
    seed independently of every other random stream.

    >>> layer = MotorLayer(MotorLayerConfig(noise_sigma=0.0), dt=0.01)
    >>> state = layer.initial_state(1)
    >>> state, omega_cmd = layer.step(state, torch.ones(1, 4))
    >>> [round(v, 1) for v in omega_cmd[0].tolist()]  # s = 0.16, t = 0.0256 -> clipped up to 150
    [150.0, 150.0, 150.0, 150.0]
    """

    def __init__(
        self,
        config: MotorLayerConfig | None = None,
        dt: float = 0.01,
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float32,
        seed: int = 0,
    ) -> None:
        self.config = config or MotorLayerConfig()
        self.gain = self.config.filter_gain(dt)
        self.device = torch.device(device)
        self.dtype = dtype
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)

    def seed(self, seed: int) -> None:
        """Reseed the noise generator."""
        self.generator.manual_seed(seed)

    def initial_state(self, num_envs: int) -> MotorLayerState:
        """Filter, noise and last command all zero (SPEC §3: everything starts at rest)."""
        zeros = torch.zeros(num_envs, 4, device=self.device, dtype=self.dtype)
        return MotorLayerState(zeros, zeros.clone(), zeros.clone())

    def reset_where(self, state: MotorLayerState, done: Tensor) -> MotorLayerState:
        """Zero the copies where ``done`` (N,) is true, without branching."""
        keep = (~done).unsqueeze(-1).to(self.dtype)
        return MotorLayerState(state.filtered * keep, state.noise * keep, state.command * keep)

    def step(self, state: MotorLayerState, action: Tensor) -> tuple[MotorLayerState, Tensor]:
        """One control step: ``action`` (N, 4) -> (new state, rotor speed command (N, 4) in rad/s)."""
        white = torch.randn(state.noise.shape, generator=self.generator, device=self.device, dtype=self.dtype)
        return motor_layer_step(state, action, white, self.config, self.gain)


def motor_layer_step(
    state: MotorLayerState, action: Tensor, white: Tensor, cfg: MotorLayerConfig, gain: float
) -> tuple[MotorLayerState, Tensor]:
    """Pure form of `MotorLayer.step`, with the standard-normal draw ``white`` (N, 4) passed in.

    Kept free of random draws so that a caller can fuse it under torch.compile (generators do not trace).
    """
    u = (action.clamp(-1.0, 1.0) + 1.0) * 0.5
    filtered = state.filtered + gain * (u.sqrt() - state.filtered)
    noise = state.noise + cfg.noise_theta * (0.0 - state.noise) + cfg.noise_sigma * white
    thrust = (filtered * filtered + u * noise).clamp(0.0, 1.0)
    omega_cmd = (cfg.speed_scale * thrust).clamp(cfg.min_speed, cfg.max_speed)
    return MotorLayerState(filtered, noise, u), omega_cmd
