"""An independent MuJoCo reference of the RotorS Hummingbird (SPEC §1), for sim2sim checks.

MuJoCo integrates the rigid body (one free body, the given mass and diagonal inertia, gravity, nothing
else); the rotor model of SPEC §1 is written again here in numpy, in the world frame, without reusing
`curiofly.dynamics`, so that a sign or constant error in either implementation shows up as disagreement.

Frames, checked against MuJoCo's documentation (overview, "free joints") and by experiment:

- ``qpos`` of the free joint is the world position of the body origin, then the unit quaternion
  (w, x, y, z) that takes body coordinates to world coordinates: the same convention as `VehicleState`.
- ``qvel[0:3]`` is the world-frame linear velocity of the body origin, ``qvel[3:6]`` the **body-frame**
  angular velocity (a body yawed by 90° with ``qvel[3:6] = (1, 0, 0)`` tilts about the world y axis).
- ``xfrc_applied[body]`` is a **world-frame** force and torque at the body's centre of mass, which is the
  body origin here (a world-x torque on the yawed body gives body-frame ``qacc[3:6] = (0, -1/I_yy, 0)``).

The wrench is evaluated in MuJoCo's control callback, which MuJoCo calls at each of the four stages of its
RK4 step with that stage's ``qpos``/``qvel`` (documented under ``mjcb_control``); the rotor speeds stay
those before the motor update for the whole step (RotorS's one-step lag), and the exact motor filter runs
after each step. The callback is process-global MuJoCo state: it is installed for the duration of one
`simulate_reference` call and the previous one is restored afterwards, so the function is not thread-safe.

Why MuJoCo's RK4 with the wrench re-evaluated at every stage (measured at 1 ms, float64, against the same
model at 0.1 ms; 2-s flights from tilts up to 30 deg with random rates and constant rotor speeds, so that only
the rigid-body integration differs):

- RK4, wrench per stage: 1e-12 m and 5e-11 deg, i.e. converged; a 1-s free fall is exact to 1e-14 m.
- RK4, a world-frame wrench set once before ``mj_step`` and held over the step: 4-10 mm, 0.09-0.32 deg.
  The thrust does not turn with the body inside the step, a first-order error.
- Euler (MuJoCo's default, semi-implicit): 6-10 mm, 0.04-0.34 deg, and a 1-s free fall ends g h / 2 = 4.9 mm
  low (fails the 1 mm free-fall bar).

Under changing commands the result still depends on ``physics_dt`` (about 6 mm after 2 s from 1 ms to 0.1 ms)
through RotorS's one-step force lag, which is part of the model at a given physics step, not an integration
error: compare against a simulator run at the same physics step.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from curiofly.config import VehicleConfig

__all__ = ["build_model", "motor_update", "rotor_positions", "rotor_wrench", "simulate_reference"]

_BODY = 1  # body id of the vehicle (0 is the world)

# Reaction torque sign per rotor: rotors 0 and 2 turn cw and push the body ccw (+z), 1 and 3 the other way.
_YAW_SIGN = np.array([1.0, -1.0, 1.0, -1.0])  # (4,)


def _import_mujoco() -> Any:
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "curiofly.validate.mujoco_reference needs MuJoCo: pip install 'curiofly[mujoco]'"
        ) from exc
    return mujoco


def rotor_positions(vehicle: VehicleConfig) -> np.ndarray:
    """Rotor hub positions in the body frame, "+" layout: 0 at +x, 1 at +y, 2 at -x, 3 at -y.

    Returns:
        (4, 3) array, m; every hub ``vehicle.rotor_height`` above the body origin.
    """
    arm, h = vehicle.arm_length, vehicle.rotor_height
    return np.array([[arm, 0.0, h], [0.0, arm, h], [-arm, 0.0, h], [0.0, -arm, h]])


def rotor_wrench(
    vehicle: VehicleConfig,
    rot: np.ndarray,
    vel: np.ndarray,
    omega: np.ndarray,
    rotor_speed: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """World-frame force and torque (about the body origin) of the four rotors, SPEC §1.

    Per rotor i with hub position r_i (world), axis z (the body z axis in the world), speed w_i:
    thrust k_f w_i^2 z and drag -|w_i| c_d v_perp,i, both applied at the hub (so they also give r_i x F);
    the reaction torque +-k_m k_f w_i^2 z; the rolling moment -|w_i| c_r v_perp,i, where v_perp,i is the hub
    velocity v + omega x r_i with its component along z removed.

    Args:
        vehicle: the vehicle's constants.
        rot: (3, 3) rotation matrix, body -> world.
        vel: (3,) world-frame linear velocity of the body origin, m/s.
        omega: (3,) body-frame angular velocity, rad/s.
        rotor_speed: (4,) rotor speeds, rad/s.

    Returns:
        ``(force (3,), torque (3,))`` in the world frame, N and N m.
    """
    axis = rot[:, 2]  # (3,) rotor axis = body z, in the world
    arms = rotor_positions(vehicle) @ rot.T  # (4, 3) hub positions relative to the origin, world
    v_hub = vel + np.cross(rot @ omega, arms)  # (4, 3)
    v_perp = v_hub - np.outer(v_hub @ axis, axis)  # (4, 3)
    spin = np.abs(rotor_speed)  # (4,)
    thrust = vehicle.motor_constant * rotor_speed**2  # (4,)
    hub_force = np.outer(thrust, axis) - (vehicle.rotor_drag_coefficient * spin)[:, None] * v_perp  # (4, 3)
    force = hub_force.sum(axis=0)
    torque = (
        np.cross(arms, hub_force).sum(axis=0)
        + vehicle.moment_constant * float(_YAW_SIGN @ thrust) * axis
        - vehicle.rolling_moment_coefficient * (spin @ v_perp)
    )
    return force, torque


def motor_update(vehicle: VehicleConfig, speed: np.ndarray, command: np.ndarray, dt: float) -> np.ndarray:
    """One exact step of the asymmetric first-order motor model: w <- a w + (1 - a) w_cmd, a = exp(-dt/tau).

    Args:
        vehicle: the vehicle's constants (time constants, command clamp).
        speed: (4,) rotor speeds, rad/s.
        command: (4,) rotor speed commands, rad/s; clamped to [0, max_rotor_speed].
        dt: step length, s.

    Returns:
        (4,) rotor speeds after ``dt``.
    """
    command = np.clip(command, 0.0, vehicle.max_rotor_speed)
    tau = np.where(command > speed, vehicle.time_constant_up, vehicle.time_constant_down)
    alpha = np.exp(-dt / tau)
    return alpha * speed + (1.0 - alpha) * command


def _mjcf(vehicle: VehicleConfig, physics_dt: float, integrator: str) -> str:
    ixx, iyy, izz = vehicle.inertia
    return f"""
<mujoco model="hummingbird_reference">
  <option timestep="{physics_dt!r}" gravity="0 0 {-vehicle.gravity!r}" integrator="{integrator}"/>
  <worldbody>
    <body name="vehicle" pos="0 0 0">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="{vehicle.mass!r}" diaginertia="{ixx!r} {iyy!r} {izz!r}"/>
      <geom type="box" size="{vehicle.arm_length!r} 0.01 0.01" mass="0" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
</mujoco>
"""


def build_model(vehicle: VehicleConfig, physics_dt: float = 0.001, *, integrator: str = "RK4") -> Any:
    """The MuJoCo model of the vehicle: one free body, no contacts, gravity (0, 0, -g).

    Args:
        vehicle: mass, inertia and gravity come from here.
        physics_dt: MuJoCo's timestep, s.
        integrator: MuJoCo's integrator; the reference uses "RK4" (see the module docstring for why).

    Returns:
        A ``mujoco.MjModel``.
    """
    mujoco = _import_mujoco()
    _check_dt(physics_dt, "physics_dt")
    return mujoco.MjModel.from_xml_string(_mjcf(vehicle, physics_dt, integrator))


def _check_dt(value: float, name: str) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0 (seconds), got {value!r}")


def _vector(value: Any, width: int, name: str) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != (width,):
        raise ValueError(f"{name} must have shape ({width},), got {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{name} of shape ({width},) holds a non-finite value: {array}")
    return array.copy()


def simulate_reference(
    vehicle: VehicleConfig,
    commands: np.ndarray,
    *,
    pos: np.ndarray,
    quat: np.ndarray,
    vel: np.ndarray,
    omega: np.ndarray,
    rotor_speed: np.ndarray,
    control_dt: float = 0.01,
    physics_dt: float = 0.001,
) -> dict[str, np.ndarray]:
    """Fly the MuJoCo reference under rotor speed commands held for one control step each.

    Every ``physics_dt`` MuJoCo step (RK4) applies the SPEC §1 rotor wrench computed from MuJoCo's own
    state with the rotor speeds before the motor update, then the motor filter advances by ``physics_dt``.

    Args:
        vehicle: the vehicle's constants.
        commands: (K, 4) rotor speed commands, rad/s, one row per control step.
        pos: (3,) initial world position, m.
        quat: (4,) initial attitude (w, x, y, z), body -> world; normalised here.
        vel: (3,) initial world-frame linear velocity, m/s.
        omega: (3,) initial body-frame angular velocity, rad/s.
        rotor_speed: (4,) initial rotor speeds, rad/s, >= 0.
        control_dt: how long each command row is held, s; a whole multiple of ``physics_dt``.
        physics_dt: MuJoCo's timestep and the motor filter's step, s.

    Returns:
        The state at the K + 1 control-step boundaries (index 0 is the initial state), float64:
        ``pos`` (K+1, 3) world, ``quat`` (K+1, 4) (w, x, y, z), ``vel`` (K+1, 3) world,
        ``omega`` (K+1, 3) body, ``rotor_speed`` (K+1, 4).

    Raises:
        ValueError: on a wrong shape, a non-finite value, a zero quaternion, a negative rotor speed, or a
            ``control_dt`` that is not a whole multiple of ``physics_dt``.
        ImportError: if MuJoCo is not installed.

    >>> from curiofly.config import VehicleConfig
    >>> v = VehicleConfig()
    >>> hover = np.full((10, 4), v.hover_rotor_speed)
    >>> out = simulate_reference(v, hover, pos=[0, 0, 1], quat=[1, 0, 0, 0], vel=[0, 0, 0],
    ...                          omega=[0, 0, 0], rotor_speed=hover[0])
    >>> out["pos"].shape, bool(abs(out["pos"][-1, 2] - 1.0) < 1e-6)
    ((11, 3), True)
    """
    return _simulate(
        vehicle,
        commands,
        pos=pos,
        quat=quat,
        vel=vel,
        omega=omega,
        rotor_speed=rotor_speed,
        control_dt=control_dt,
        physics_dt=physics_dt,
        integrator="RK4",
        per_stage=True,
    )


def _simulate(
    vehicle: VehicleConfig,
    commands: np.ndarray,
    *,
    pos: np.ndarray,
    quat: np.ndarray,
    vel: np.ndarray,
    omega: np.ndarray,
    rotor_speed: np.ndarray,
    control_dt: float,
    physics_dt: float,
    integrator: str,
    per_stage: bool,
) -> dict[str, np.ndarray]:
    """`simulate_reference` with the integrator and the wrench update as options (for measurements)."""
    if not isinstance(vehicle, VehicleConfig):
        raise ValueError(f"vehicle must be a VehicleConfig, got {type(vehicle).__name__}")
    cmd = np.asarray(commands, dtype=np.float64)
    if cmd.ndim != 2 or cmd.shape[1] != 4:
        raise ValueError(
            f"commands must have shape (K, 4) (rad/s, one row per control step), got {cmd.shape}"
        )
    if not np.isfinite(cmd).all():
        raise ValueError(f"commands of shape (K, 4) = {cmd.shape} hold a non-finite value")
    pos0, vel0, omega0 = (_vector(x, 3, n) for x, n in ((pos, "pos"), (vel, "vel"), (omega, "omega")))
    quat0 = _vector(quat, 4, "quat")
    norm = float(np.linalg.norm(quat0))
    if norm < 1e-9:
        raise ValueError(f"quat of shape (4,) must be a nonzero (w, x, y, z) quaternion, got {quat0}")
    quat0 /= norm
    speed = _vector(rotor_speed, 4, "rotor_speed")
    if (speed < 0).any():
        raise ValueError(f"rotor_speed of shape (4,) must be >= 0, got {speed}")
    _check_dt(control_dt, "control_dt")
    _check_dt(physics_dt, "physics_dt")
    substeps = round(control_dt / physics_dt)
    if substeps < 1 or abs(substeps * physics_dt - control_dt) > 1e-9 * control_dt:
        raise ValueError(
            f"control_dt ({control_dt!r}) must be a whole multiple of physics_dt ({physics_dt!r})"
        )

    mujoco = _import_mujoco()
    model = mujoco.MjModel.from_xml_string(_mjcf(vehicle, physics_dt, integrator))
    data = mujoco.MjData(model)
    data.qpos[:] = np.concatenate((pos0, quat0))
    data.qvel[:] = np.concatenate((vel0, omega0))

    def apply_wrench(m: Any, d: Any) -> None:
        # xmat comes from MuJoCo's kinematics of this (stage's) qpos; qvel is (world v, body omega).
        force, torque = rotor_wrench(vehicle, d.xmat[_BODY].reshape(3, 3), d.qvel[0:3], d.qvel[3:6], speed)
        d.xfrc_applied[_BODY, 0:3] = force
        d.xfrc_applied[_BODY, 3:6] = torque

    k = cmd.shape[0]
    out = {
        "pos": np.empty((k + 1, 3)),
        "quat": np.empty((k + 1, 4)),
        "vel": np.empty((k + 1, 3)),
        "omega": np.empty((k + 1, 3)),
        "rotor_speed": np.empty((k + 1, 4)),
    }

    def record(i: int) -> None:
        out["pos"][i] = data.qpos[0:3]
        out["quat"][i] = data.qpos[3:7] / np.linalg.norm(data.qpos[3:7])
        out["vel"][i] = data.qvel[0:3]
        out["omega"][i] = data.qvel[3:6]
        out["rotor_speed"][i] = speed

    record(0)
    previous = mujoco.get_mjcb_control()
    mujoco.set_mjcb_control(apply_wrench if per_stage else None)
    try:
        for i in range(k):
            for _ in range(substeps):
                if not per_stage:
                    mujoco.mj_kinematics(model, data)
                    apply_wrench(model, data)
                mujoco.mj_step(model, data)
                # In place: the callback reads `speed`. Forces of this step used the speed before this update.
                speed[:] = motor_update(vehicle, speed, cmd[i], physics_dt)
            record(i + 1)
    finally:
        mujoco.set_mjcb_control(previous)
    return out
