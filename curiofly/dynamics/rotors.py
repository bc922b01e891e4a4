"""Rotor forces and torques, and the motor model of RotorS (SPEC §1).

Layout "+": rotor 0 at +x (cw), 1 at +y (ccw), 2 at -x (cw), 3 at -y (ccw), hubs ``rotor_height`` above
the body origin. Everything here is a pure function of tensors, so it fuses under torch.compile.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from curiofly.config import VehicleConfig

__all__ = ["RotorGeometry", "body_wrench", "lagged_rotor_means", "motor_filter"]


@dataclass(frozen=True)
class RotorGeometry:
    """Constant tensors of the rotor layout, each (4,), on one device and dtype."""

    x: Tensor  # hub x in the body frame, m
    y: Tensor  # hub y in the body frame, m
    yaw_sign: Tensor  # +1 for cw rotors (0, 2), -1 for ccw (1, 3): tau_z = k_m * sum(sign * T)

    @classmethod
    def build(cls, cfg: VehicleConfig, device: torch.device, dtype: torch.dtype) -> RotorGeometry:
        length = cfg.arm_length

        def t(values: tuple[float, ...]) -> Tensor:
            return torch.tensor(values, device=device, dtype=dtype)

        return cls(
            x=t((length, 0.0, -length, 0.0)),
            y=t((0.0, length, 0.0, -length)),
            yaw_sign=t((1.0, -1.0, 1.0, -1.0)),
        )


def body_wrench(
    vel_body: Tensor, omega: Tensor, speed: Tensor, speed_sq: Tensor, cfg: VehicleConfig, geo: RotorGeometry
) -> tuple[Tensor, Tensor]:
    """Total rotor force and torque in the body frame.

    Args:
        vel_body: (N, 3) linear velocity of the body origin in the body frame.
        omega: (N, 3) body angular velocity.
        speed: (N, 4) rotor speeds |w| acting over the integration step (drag and rolling moment).
        speed_sq: (N, 4) squared rotor speeds acting over the step (thrust and yaw torque).
        cfg: vehicle constants.
        geo: rotor layout.

    Returns:
        force (N, 3) and torque (N, 3), both in the body frame, about the body origin.
    """
    h = cfg.rotor_height
    wx, wy, wz = omega[:, 0:1], omega[:, 1:2], omega[:, 2:3]  # (N, 1) each
    # Hub velocity v + omega x r_i, with its component along the rotor axis (body z) removed: (N, 4).
    hub_vx = vel_body[:, 0:1] + wy * h - wz * geo.y
    hub_vy = vel_body[:, 1:2] + wz * geo.x - wx * h
    thrust = cfg.motor_constant * speed_sq  # (N, 4)
    drag_x = -cfg.rotor_drag_coefficient * speed * hub_vx  # rotor drag opposes the hub's in-plane motion
    drag_y = -cfg.rotor_drag_coefficient * speed * hub_vy
    # r_i x (drag_x, drag_y, thrust) with r_i = (x_i, y_i, h), plus yaw reaction and rolling moment.
    torque_x = geo.y * thrust - h * drag_y - cfg.rolling_moment_coefficient * speed * hub_vx
    torque_y = h * drag_x - geo.x * thrust - cfg.rolling_moment_coefficient * speed * hub_vy
    torque_z = geo.x * drag_y - geo.y * drag_x + cfg.moment_constant * geo.yaw_sign * thrust
    force = torch.stack((drag_x.sum(-1), drag_y.sum(-1), thrust.sum(-1)), dim=-1)
    torque = torch.stack((torque_x.sum(-1), torque_y.sum(-1), torque_z.sum(-1)), dim=-1)
    return force, torque


def motor_filter(rotor_speed: Tensor, command: Tensor, dt: float, cfg: VehicleConfig) -> Tensor:
    """One exactly discretised first-order motor step, asymmetric up/down (RotorS's motor model).

    w <- a w + (1 - a) w_cmd with a = exp(-dt / tau); tau_up when the command is above the speed.
    The command is clamped to [0, max_rotor_speed] first.
    """
    command = command.clamp(0.0, cfg.max_rotor_speed)
    alpha_up = math.exp(-dt / cfg.time_constant_up)
    alpha_down = math.exp(-dt / cfg.time_constant_down)
    # Arithmetic rather than torch.where on Python floats, which would yield float32 under float64.
    alpha = alpha_down + (alpha_up - alpha_down) * (command > rotor_speed).to(rotor_speed.dtype)
    return alpha * rotor_speed + (1.0 - alpha) * command


def lagged_rotor_means(
    rotor_speed: Tensor, command: Tensor, first: int, count: int, motor_dt: float, cfg: VehicleConfig
) -> tuple[Tensor, Tensor]:
    """Mean of w and of w^2 over motor steps ``first .. first + count - 1`` of a control step.

    RotorS steps the motor filter once per physics step of ``motor_dt`` and computes the forces of step k
    from the speed before that step's update, w_k = c + (w_0 - c) a^k (c the clamped command, constant
    over the control step, so the filter moves monotonically and up/down never switches). When the rigid
    body is integrated with a coarser step than the motor, holding these means over it keeps the thrust
    impulse of RotorS at ``motor_dt`` exact, instead of stretching the one-step lag to the coarse step.

    Args:
        rotor_speed: (N, 4) speeds w_0 at the start of the control step.
        command: (N, 4) rotor speed command (clamped here to [0, max_rotor_speed]).
        first: index of the first motor step of the integration step.
        count: number of motor steps it spans (>= 1).
        motor_dt: length of one motor step, s.
        cfg: vehicle constants.

    Returns:
        mean speed (N, 4) and mean squared speed (N, 4).
    """
    command = command.clamp(0.0, cfg.max_rotor_speed)
    up = (command > rotor_speed).to(rotor_speed.dtype)
    gap = rotor_speed - command

    def geometric_mean(tau: float, power: int) -> float:
        a = math.exp(-power * motor_dt / tau)
        return sum(a**k for k in range(first, first + count)) / count

    def pick(fn_up: float, fn_down: float) -> Tensor:
        return fn_down + (fn_up - fn_down) * up

    up_tau, down_tau = cfg.time_constant_up, cfg.time_constant_down
    mean_1 = pick(geometric_mean(up_tau, 1), geometric_mean(down_tau, 1))  # mean of a^k
    mean_2 = pick(geometric_mean(up_tau, 2), geometric_mean(down_tau, 2))  # mean of a^2k
    speed = command + gap * mean_1
    speed_sq = command * command + 2.0 * command * gap * mean_1 + gap * gap * mean_2
    return speed, speed_sq
