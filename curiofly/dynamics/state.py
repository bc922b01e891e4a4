"""The batched vehicle state."""

from __future__ import annotations

from typing import NamedTuple

from torch import Tensor

__all__ = ["VehicleState"]


class VehicleState(NamedTuple):
    """State of N vehicles; every field is a tensor on the simulator's device and dtype."""

    pos: Tensor  # (N, 3) world-frame position of the body origin, m
    quat: Tensor  # (N, 4) unit quaternion (w, x, y, z), body -> world
    vel: Tensor  # (N, 3) world-frame linear velocity, m/s
    omega: Tensor  # (N, 3) body-frame angular velocity, rad/s
    rotor_speed: Tensor  # (N, 4) rotor speeds, rad/s (motor-model state)
