"""Batched rigid-body dynamics of the RotorS Hummingbird (SPEC §1): pure functions on tensors."""

from curiofly.dynamics.simulator import Simulator
from curiofly.dynamics.state import VehicleState

__all__ = ["Simulator", "VehicleState"]
