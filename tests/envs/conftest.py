"""Helpers for the task-env tests: quiet configs and constructed states."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
import torch

from curiofly.config import HoverConfig, L2FCConfig, MotorLayerConfig, TaskConfig
from curiofly.dynamics.rotations import quat_from_euler
from curiofly.envs import BatchedQuadEnv, make_env

QUIET = MotorLayerConfig(noise_sigma=0.0)
"""Motor noise off: deterministic flight for hand-checked tests."""


def quiet_l2fc(**kw: object) -> L2FCConfig:
    return L2FCConfig(motor=QUIET, **kw)  # type: ignore[arg-type]


def quiet_hover(**kw: object) -> HoverConfig:
    return HoverConfig(motor=QUIET, **kw)  # type: ignore[arg-type]


def place(
    env: BatchedQuadEnv,
    pos: tuple[float, float, float] | None = None,
    rpy_deg: tuple[float, float, float] | None = None,
    vel: tuple[float, float, float] | None = None,
    omega: tuple[float, float, float] | None = None,
    rotor_speed: float | None = None,
    filtered: float | None = None,
    heading_deg: float | None = None,
    obstacles: list[tuple[float, float]] | None = None,
    step: int | None = None,
    hold: int | None = None,
) -> None:
    """Overwrite parts of every copy's state (the same values for all copies)."""
    state = env.state
    assert state is not None
    n = env.num_envs

    def full(values: tuple[float, ...] | list[float]) -> torch.Tensor:
        return torch.tensor(values, dtype=env.dtype).expand(n, len(values)).clone()

    v = state.vehicle
    if pos is not None:
        v = v._replace(pos=full(pos))
    if rpy_deg is not None:
        r, p, y = (torch.full((n,), math.radians(a), dtype=env.dtype) for a in rpy_deg)
        v = v._replace(quat=quat_from_euler(r, p, y))
    if vel is not None:
        v = v._replace(vel=full(vel))
    if omega is not None:
        v = v._replace(omega=full(omega))
    if rotor_speed is not None:
        v = v._replace(rotor_speed=torch.full((n, 4), rotor_speed, dtype=env.dtype))
    motor = state.motor
    if filtered is not None:
        motor = motor._replace(filtered=torch.full((n, 4), filtered, dtype=env.dtype))
    state = state._replace(vehicle=v, motor=motor)
    if heading_deg is not None:
        a = math.radians(heading_deg)
        state = state._replace(heading=full((math.cos(a), math.sin(a))))
    if obstacles is not None:
        o = torch.zeros(n, 3, 2, dtype=env.dtype)
        for j, xy in enumerate(obstacles):
            o[:, j] = torch.tensor(xy, dtype=env.dtype)
        state = state._replace(obstacles=o)
    if step is not None:
        state = state._replace(step=torch.full((n,), step, dtype=torch.int64))
    if hold is not None:
        state = state._replace(hold=torch.full((n,), hold, dtype=torch.int64))
    env.state = state


def hover_action(env) -> torch.Tensor:
    """(N, 4) actions whose steady motor command u hovers the vehicle (SPEC §2)."""
    u = env.vehicle.hover_rotor_speed / 1000.0
    return torch.full((env.num_envs, 4), 2 * u - 1)


def place_hovering(env, pos=(0.0, 0.0, 1.5), **kw) -> None:
    """`place` the vehicle level at ``pos`` with rotors and command filter at hover."""
    u = env.vehicle.hover_rotor_speed / 1000.0
    place(env, pos=pos, rpy_deg=(0.0, 0.0, 0.0), rotor_speed=env.vehicle.hover_rotor_speed,
          filtered=math.sqrt(u), heading_deg=0.0, **kw)  # fmt: skip


@pytest.fixture
def make() -> Callable[..., BatchedQuadEnv]:
    """``make(cfg, n=1, seed=0)``: an eager env, reset."""

    def build(cfg: TaskConfig, n: int = 1, seed: int = 0, **kw: object) -> BatchedQuadEnv:
        task = "l2fc" if isinstance(cfg, L2FCConfig) else "hover"
        env = make_env(task, n, seed=seed, config=cfg, compile=False, **kw)  # type: ignore[arg-type]
        env.reset(seed=seed)
        return env

    return build
