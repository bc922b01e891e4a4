"""Quaternion and rotation helpers on batched tensors.

Quaternions are (w, x, y, z), unit, and rotate body-frame vectors into the world frame. Euler angles are
roll phi, pitch theta, yaw psi in Z-Y-X order: R = Rz(psi) Ry(theta) Rx(phi).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = [
    "euler_from_quat",
    "quat_angle",
    "quat_from_euler",
    "quat_mul",
    "quat_to_rotmat",
    "rotmat_from_euler",
    "wrap_angle",
]


def quat_mul(q: Tensor, r: Tensor) -> Tensor:
    """Hamilton product q ⊗ r of (..., 4) quaternions."""
    qw, qx, qy, qz = q.unbind(-1)
    rw, rx, ry, rz = r.unbind(-1)
    return torch.stack(
        (
            qw * rw - qx * rx - qy * ry - qz * rz,
            qw * rx + qx * rw + qy * rz - qz * ry,
            qw * ry - qx * rz + qy * rw + qz * rx,
            qw * rz + qx * ry - qy * rx + qz * rw,
        ),
        dim=-1,
    )


def quat_to_rotmat(q: Tensor) -> Tensor:
    """(..., 4) unit quaternion -> (..., 3, 3) rotation matrix (body to world)."""
    w, x, y, z = q.unbind(-1)
    rows = (
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    )  # fmt: skip
    return torch.stack(rows, dim=-1).reshape(*q.shape[:-1], 3, 3)


def quat_from_euler(roll: Tensor, pitch: Tensor, yaw: Tensor) -> Tensor:
    """Z-Y-X Euler angles (...,) -> (..., 4) quaternion."""
    cr, sr = torch.cos(roll / 2), torch.sin(roll / 2)
    cp, sp = torch.cos(pitch / 2), torch.sin(pitch / 2)
    cy, sy = torch.cos(yaw / 2), torch.sin(yaw / 2)
    return torch.stack(
        (
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ),
        dim=-1,
    )


def euler_from_quat(q: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """(..., 4) unit quaternion -> Z-Y-X (roll, pitch, yaw), each (...,), yaw in (-pi, pi]."""
    w, x, y, z = q.unbind(-1)
    roll = torch.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = torch.asin(torch.clamp(2 * (w * y - z * x), -1.0, 1.0))
    yaw = torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def rotmat_from_euler(roll: Tensor, pitch: Tensor, yaw: Tensor) -> Tensor:
    """Z-Y-X Euler angles (...,) -> (..., 3, 3) rotation matrix Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = torch.cos(roll), torch.sin(roll)
    cp, sp = torch.cos(pitch), torch.sin(pitch)
    cy, sy = torch.cos(yaw), torch.sin(yaw)
    rows = (
        cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
        sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
        -sp, cp * sr, cp * cr,
    )  # fmt: skip
    return torch.stack(rows, dim=-1).reshape(*roll.shape, 3, 3)


def quat_angle(q1: Tensor, q2: Tensor) -> Tensor:
    """Angle in rad of the rotation that takes q1 to q2, (...,); sign-invariant (q and -q agree)."""
    dot = torch.abs((q1 * q2).sum(-1)).clamp(max=1.0)
    return 2.0 * torch.acos(dot)


def wrap_angle(angle: Tensor) -> Tensor:
    """Wrap to (-pi, pi]."""
    wrapped = torch.remainder(angle + math.pi, 2 * math.pi) - math.pi
    return torch.where(wrapped == -math.pi, torch.full_like(wrapped, math.pi), wrapped)
