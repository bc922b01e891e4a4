"""Frozen configuration dataclasses, one per component (SPEC.md gives every default).

Each component receives only its own sub-config. Derived values are properties, never assigned at run
time. Every field has a docstring: the CLI is generated from them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Literal

__all__ = ["MotorLayerConfig", "SimConfig", "VehicleConfig", "check_positive", "check_range"]


def check_positive(obj: object, *names: str) -> None:
    """Raise ValueError naming the first field of ``obj`` among ``names`` that is not > 0 and finite."""
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{type(obj).__name__}.{name} must be a finite number > 0, got {value!r}")


def check_range(obj: object, name: str, low: float, high: float) -> None:
    """Raise ValueError unless ``low <= obj.name <= high``."""
    value = getattr(obj, name)
    if not (isinstance(value, (int, float)) and low <= value <= high):
        raise ValueError(f"{type(obj).__name__}.{name} must be in [{low}, {high}], got {value!r}")


@dataclass(frozen=True)
class VehicleConfig:
    """AscTec Hummingbird as RotorS models it (SPEC §1)."""

    mass: float = 0.716
    """Mass in kg: base 0.68 + 4 rotors x 0.009. Gazebo also mounted a 0.015 kg IMU link (0.731 kg)."""
    inertia: tuple[float, float, float] = (0.007, 0.007, 0.012)
    """Diagonal of the body inertia in kg m^2."""
    arm_length: float = 0.17
    """Distance of each rotor hub from the body origin in the body xy plane, m."""
    rotor_height: float = 0.01
    """Height of the rotor hubs above the body origin, m."""
    motor_constant: float = 8.54858e-06
    """k_f: thrust per rotor T = k_f w^2, N/(rad/s)^2."""
    moment_constant: float = 0.016
    """k_m: yaw torque per newton of thrust, m. Rotors 0 and 2 turn cw, 1 and 3 ccw."""
    rotor_drag_coefficient: float = 8.06428e-05
    """Rotor drag F = -|w| c v_perp on each hub, N s/m per rad/s."""
    rolling_moment_coefficient: float = 1e-06
    """Rolling moment M = -|w| c v_perp on the body, per rotor."""
    time_constant_up: float = 0.0125
    """Motor time constant when the command is above the current speed, s."""
    time_constant_down: float = 0.025
    """Motor time constant when the command is below the current speed, s."""
    max_rotor_speed: float = 838.0
    """Motor command clamp, rad/s."""
    gravity: float = 9.8
    """Gravity, m/s^2 (RotorS basic.world; empty.world uses 9.8066)."""
    collision_radius: float = 0.40
    """Horizontal collision radius of the vehicle, m (used by the task for obstacle hits)."""

    def __post_init__(self) -> None:
        check_positive(
            self,
            "mass",
            "arm_length",
            "motor_constant",
            "moment_constant",
            "time_constant_up",
            "time_constant_down",
            "max_rotor_speed",
            "gravity",
            "collision_radius",
        )
        if len(self.inertia) != 3 or not all(math.isfinite(i) and i > 0 for i in self.inertia):
            raise ValueError(f"VehicleConfig.inertia must be three finite numbers > 0, got {self.inertia!r}")
        for name in ("rotor_height", "rotor_drag_coefficient", "rolling_moment_coefficient"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"VehicleConfig.{name} must be a finite number >= 0, got {value!r}")

    @property
    def hover_rotor_speed(self) -> float:
        """Rotor speed at which four rotors carry the weight: sqrt(m g / 4 k_f) (453.0 rad/s at 0.716 kg)."""
        return math.sqrt(self.mass * self.gravity / (4.0 * self.motor_constant))


@dataclass(frozen=True)
class SimConfig:
    """Time stepping of the batched simulator."""

    dt: float = 0.01
    """Control step, s: the policy acts at 100 Hz (paper)."""
    substeps: int = 1
    """Rigid-body integration substeps per control step. The motor filter and RotorS's one-step force lag
    run per substep. Default from the accuracy/speed measurement in docs/simulator.md."""
    integrator: Literal["rk4", "euler"] = "rk4"
    """'rk4' (classic Runge-Kutta, forces re-evaluated at each stage) or 'euler' (semi-implicit)."""
    dtype: Literal["float32", "float64"] = "float32"
    """Floating-point precision of the state."""
    compile: bool = False
    """Fuse the control step with torch.compile (needs a C++ compiler on CPU; much faster for large N)."""

    def __post_init__(self) -> None:
        check_positive(self, "dt")
        if not isinstance(self.substeps, int) or self.substeps < 1:
            raise ValueError(f"SimConfig.substeps must be an int >= 1, got {self.substeps!r}")
        if self.integrator not in ("rk4", "euler"):
            raise ValueError(f"SimConfig.integrator must be 'rk4' or 'euler', got {self.integrator!r}")
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"SimConfig.dtype must be 'float32' or 'float64', got {self.dtype!r}")

    @property
    def physics_dt(self) -> float:
        """Length of one integration substep, s."""
        return self.dt / self.substeps


@dataclass(frozen=True)
class MotorLayerConfig:
    """The authors' command layer between the policy's action and the motor model (SPEC §2)."""

    damping_time: float = 0.25
    """Time constant of the low-pass filter on sqrt(u), s (same up and down)."""
    noise_theta: float = 0.15
    """Ornstein-Uhlenbeck mean reversion of the multiplicative motor noise, per control step."""
    noise_sigma: float = 0.01
    """Ornstein-Uhlenbeck noise scale, per control step. 0 disables the noise."""
    speed_scale: float = 1000.0
    """Motor speed command per unit of thrust command, rad/s."""
    min_speed: float = 150.0
    """Lower clip of the motor speed command, rad/s."""
    max_speed: float = 800.0
    """Upper clip of the motor speed command, rad/s."""

    def __post_init__(self) -> None:
        check_positive(self, "damping_time", "speed_scale", "max_speed")
        check_range(self, "noise_theta", 0.0, 1.0)
        if not (math.isfinite(self.noise_sigma) and self.noise_sigma >= 0):
            raise ValueError(f"MotorLayerConfig.noise_sigma must be >= 0, got {self.noise_sigma!r}")
        if not (0 <= self.min_speed < self.max_speed):
            raise ValueError(
                f"MotorLayerConfig.min_speed must be in [0, max_speed={self.max_speed}), got {self.min_speed!r}"
            )

    def filter_gain(self, dt: float) -> float:
        """c = min(1, 4 dt / damping_time): 0.16 at dt = 0.01 s."""
        return min(1.0, 4.0 * dt / self.damping_time)


def field_names(cls: type) -> list[str]:
    """Names of a dataclass's fields, in order (used by the CLI and the tests)."""
    return [f.name for f in fields(cls)]
