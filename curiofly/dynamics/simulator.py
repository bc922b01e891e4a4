"""The batched quadcopter simulator: N Hummingbirds on one torch device."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from curiofly.config import SimConfig, VehicleConfig
from curiofly.dynamics.integrators import build_control_step
from curiofly.dynamics.rotors import RotorGeometry
from curiofly.dynamics.state import VehicleState

__all__ = ["Simulator"]


class Simulator:
    """Steps N vehicles at once under per-rotor speed commands.

    >>> sim = Simulator()
    >>> state = sim.initial_state(2, pos=torch.tensor([[0.0, 0.0, 1.5]] * 2))
    >>> hover = torch.full((2, 4), sim.vehicle.hover_rotor_speed)
    >>> state = sim.step(state._replace(rotor_speed=hover), hover)
    >>> bool((state.pos[:, 2] - 1.5).abs().max() < 1e-4)
    True
    """

    def __init__(
        self,
        vehicle: VehicleConfig | None = None,
        sim: SimConfig | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        self.vehicle = vehicle or VehicleConfig()
        self.config = sim or SimConfig()
        self.device = torch.device(device)
        self.dtype = torch.float64 if self.config.dtype == "float64" else torch.float32
        geo = RotorGeometry.build(self.vehicle, self.device, self.dtype)
        step = build_control_step(self.vehicle, self.config, geo)
        self._step: Callable[[VehicleState, Tensor], VehicleState] = (
            torch.compile(step, fullgraph=True, dynamic=False) if self.config.compile else step
        )

    def initial_state(
        self,
        num_envs: int,
        pos: Tensor | None = None,
        quat: Tensor | None = None,
        vel: Tensor | None = None,
        omega: Tensor | None = None,
        rotor_speed: Tensor | None = None,
    ) -> VehicleState:
        """A state of ``num_envs`` vehicles: at rest at the origin, level, rotors stopped, unless given."""
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")

        def take(value: Tensor | None, width: int, default: tuple[float, ...] | None = None) -> Tensor:
            if value is None:
                out = torch.zeros(num_envs, width, device=self.device, dtype=self.dtype)
                if default is not None:
                    out[:] = torch.tensor(default, dtype=self.dtype)
                return out
            value = torch.as_tensor(value, device=self.device, dtype=self.dtype)
            if value.shape != (num_envs, width):
                raise ValueError(f"expected shape ({num_envs}, {width}), got {tuple(value.shape)}")
            return value.clone()

        q = take(quat, 4, (1.0, 0.0, 0.0, 0.0))
        q = q / q.norm(dim=-1, keepdim=True)
        return VehicleState(take(pos, 3), q, take(vel, 3), take(omega, 3), take(rotor_speed, 4))

    def step(self, state: VehicleState, command: Tensor) -> VehicleState:
        """Advance one control step under rotor speed commands ``command`` (N, 4) in rad/s.

        Raises:
            ValueError: if ``command`` is not (N, 4) or holds a non-finite value.
        """
        n = state.pos.shape[0]
        if not isinstance(command, Tensor) or command.shape != (n, 4):
            shape = tuple(command.shape) if isinstance(command, Tensor) else type(command).__name__
            raise ValueError(f"rotor speed command must have shape ({n}, 4), got {shape}")
        if not bool(torch.isfinite(command).all()):
            raise ValueError(f"rotor speed command of shape ({n}, 4) holds a non-finite value")
        return self._step(state, command.to(device=self.device, dtype=self.dtype))

    def step_unchecked(self, state: VehicleState, command: Tensor) -> VehicleState:
        """`step` without input checks, for callers that validated already (the task env's hot loop)."""
        return self._step(state, command)
