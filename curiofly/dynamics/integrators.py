"""Rigid-body equations of motion, the two integrators, and ground contact.

Choices (integrator, substeps) are settled when the step function is built (`build_control_step`), so the
hot loop has no branches on configuration.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from curiofly.config import SimConfig, VehicleConfig
from curiofly.dynamics.rotations import quat_mul, quat_to_rotmat
from curiofly.dynamics.rotors import RotorGeometry, body_wrench, lagged_rotor_means, motor_filter
from curiofly.dynamics.state import VehicleState

__all__ = ["build_control_step", "derivatives"]

Derivative = tuple[Tensor, Tensor, Tensor, Tensor]  # d/dt of (pos, quat, vel, omega)


def derivatives(
    quat: Tensor,
    vel: Tensor,
    omega: Tensor,
    rotors: tuple[Tensor, Tensor],
    cfg: VehicleConfig,
    geo: RotorGeometry,
) -> Derivative:
    """Newton-Euler equations of the vehicle with the rotors' (speed, squared speed) held fixed.

    Returns d/dt of (pos (N, 3), quat (N, 4), vel (N, 3), omega (N, 3)).
    """
    rot = quat_to_rotmat(quat)  # (N, 3, 3) body -> world
    vel_body = (rot * vel.unsqueeze(-1)).sum(-2)  # R^T v
    force_body, torque = body_wrench(vel_body, omega, *rotors, cfg, geo)
    acc = (rot * force_body.unsqueeze(-2)).sum(-1) / cfg.mass  # R f / m
    acc = acc - torch.tensor((0.0, 0.0, cfg.gravity), dtype=acc.dtype, device=acc.device)
    inertia = torch.tensor(cfg.inertia, dtype=omega.dtype, device=omega.device)
    omega_dot = (torque - torch.linalg.cross(omega, inertia * omega)) / inertia  # Euler's equation
    pure = torch.cat((torch.zeros_like(omega[:, :1]), omega), dim=-1)
    quat_dot = 0.5 * quat_mul(quat, pure)
    return vel, quat_dot, acc, omega_dot


Rotors = tuple[Tensor, Tensor]  # (speed, squared speed), each (N, 4), held over one integration step


def _rk4(
    state: VehicleState, rotors: Rotors, h: float, cfg: VehicleConfig, geo: RotorGeometry
) -> VehicleState:
    """Classic RK4 over one substep with the rotors' forcing held constant over it."""
    p, q, v, w, rotor = state

    def f(q_: Tensor, v_: Tensor, w_: Tensor) -> Derivative:
        return derivatives(q_, v_, w_, rotors, cfg, geo)

    k1 = f(q, v, w)
    k2 = f(q + 0.5 * h * k1[1], v + 0.5 * h * k1[2], w + 0.5 * h * k1[3])
    k3 = f(q + 0.5 * h * k2[1], v + 0.5 * h * k2[2], w + 0.5 * h * k2[3])
    k4 = f(q + h * k3[1], v + h * k3[2], w + h * k3[3])

    def combine(x: Tensor, i: int) -> Tensor:
        return x + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])

    q_new = combine(q, 1)
    q_new = q_new / q_new.norm(dim=-1, keepdim=True)
    return VehicleState(combine(p, 0), q_new, combine(v, 2), combine(w, 3), rotor)


def _semi_implicit_euler(
    state: VehicleState, rotors: Rotors, h: float, cfg: VehicleConfig, geo: RotorGeometry
) -> VehicleState:
    """Velocities first, then positions and attitude from the new velocities (symplectic Euler)."""
    p, q, v, w, rotor = state
    _, _, acc, omega_dot = derivatives(q, v, w, rotors, cfg, geo)
    v_new = v + h * acc
    w_new = w + h * omega_dot
    pure = torch.cat((torch.zeros_like(w_new[:, :1]), w_new), dim=-1)
    q_new = q + 0.5 * h * quat_mul(q, pure)
    q_new = q_new / q_new.norm(dim=-1, keepdim=True)
    return VehicleState(p + h * v_new, q_new, v_new, w_new, rotor)


def _ground_contact(state: VehicleState) -> VehicleState:
    """The plane z = 0: no penetration, no bounce, and enough friction that a landed vehicle stays put.

    A vehicle that ends a substep below the plane is put back on it with its velocities zeroed (a fully
    inelastic contact with sticking friction), so it neither sinks, bounces nor slides.
    """
    p, q, v, w, rotor = state
    contact = p[:, 2:3] < 0.0  # (N, 1)
    p = torch.cat((p[:, :2], p[:, 2:3].clamp(min=0.0)), dim=-1)
    v = torch.where(contact, torch.zeros_like(v), v)
    w = torch.where(contact, torch.zeros_like(w), w)
    return VehicleState(p, q, v, w, rotor)


def build_control_step(
    vehicle: VehicleConfig, sim: SimConfig, geo: RotorGeometry
) -> Callable[[VehicleState, Tensor], VehicleState]:
    """Build `step(state, rotor_speed_command (N, 4)) -> state` for one control step of ``sim.dt``.

    The motor model runs at ``sim.motor_substeps`` steps per control step (RotorS's physics step, whose
    one-step force lag it reproduces); the rigid body is integrated in ``sim.substeps`` steps, each holding
    the mean rotor forcing of the motor steps it spans (`lagged_rotor_means`), then ground contact.
    The filter is discretised exactly, so rotor speeds at control-step boundaries depend on neither.
    """
    h = sim.physics_dt
    integrate = {"rk4": _rk4, "euler": _semi_implicit_euler}[sim.integrator]
    substeps, per_substep = sim.substeps, sim.motor_substeps // sim.substeps
    motor_dt = sim.dt / sim.motor_substeps

    def control_step(state: VehicleState, command: Tensor) -> VehicleState:
        start_speed = state.rotor_speed
        for j in range(substeps):
            rotors = lagged_rotor_means(start_speed, command, j * per_substep, per_substep, motor_dt, vehicle)
            state = _ground_contact(integrate(state, rotors, h, vehicle, geo))
        return state._replace(rotor_speed=motor_filter(start_speed, command, sim.dt, vehicle))

    return control_step
