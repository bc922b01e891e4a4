"""`curiofly validate physics`: named checks of the simulator against SPEC §1 and against MuJoCo.

Each check runs the simulator from a constructed state and compares one number with the value that
SPEC's formulas predict (or with the MuJoCo reference), within a tolerance.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
import torch

from curiofly.cli_parser import OneLineErrorParser
from curiofly.config import SimConfig, VehicleConfig
from curiofly.dynamics import Simulator, VehicleState
from curiofly.dynamics.rotations import quat_angle, quat_from_euler

__all__ = ["CheckResult", "main", "run_checks", "sim2sim_errors"]


@dataclass(frozen=True)
class CheckResult:
    """One named check: passed when |value - expected| <= tolerance."""

    name: str
    passed: bool
    value: float
    expected: float
    tolerance: float


def _check(name: str, value: float, expected: float, tolerance: float) -> CheckResult:
    passed = bool(math.isfinite(value) and abs(value - expected) <= tolerance)
    return CheckResult(name, passed, float(value), float(expected), float(tolerance))


def _rollout(sim: Simulator, state: VehicleState, command: torch.Tensor, steps: int) -> list[VehicleState]:
    states = [state]
    for _ in range(steps):
        state = sim.step(state, command)
        states.append(state)
    return states


def _single(sim: Simulator, **fields: tuple[float, ...]) -> VehicleState:
    return sim.initial_state(1, **{k: torch.tensor([v], dtype=sim.dtype) for k, v in fields.items()})


def _hover(sim: Simulator) -> CheckResult:
    w = sim.vehicle.hover_rotor_speed
    start = _single(sim, pos=(0.0, 0.0, 1.5), rotor_speed=(w,) * 4)
    steps = round(5.0 / sim.config.dt)
    end = _rollout(sim, start, torch.full((1, 4), w, dtype=sim.dtype), steps)[-1]
    drift = float((end.pos - start.pos).norm())
    return _check("hover: drift in 5 s at sqrt(m g / 4 k_f) [m]", drift, 0.0, 0.01)


def _free_fall(sim: Simulator) -> CheckResult:
    z0 = 10.0
    steps = round(1.0 / sim.config.dt)
    end = _rollout(sim, _single(sim, pos=(0.0, 0.0, z0)), torch.zeros(1, 4, dtype=sim.dtype), steps)[-1]
    return _check("free fall: z(1 s) [m]", float(end.pos[0, 2]), z0 - sim.vehicle.gravity / 2, 1e-3)


def _full_thrust_motor(sim: Simulator) -> CheckResult:
    """Rotor speeds from rest under an 800 rad/s command follow 800 (1 - alpha_up^k) at control steps."""
    v = sim.vehicle
    alpha = math.exp(-sim.config.dt / v.time_constant_up)
    states = _rollout(sim, _single(sim, pos=(0.0, 0.0, 1.0)), torch.full((1, 4), 800.0, dtype=sim.dtype), 10)
    errors = [abs(float(s.rotor_speed[0, 0]) - 800.0 * (1.0 - alpha**k)) for k, s in enumerate(states)]
    return _check("full thrust: rotor speed vs exact filter, max error [rad/s]", max(errors), 0.0, 0.05)


def _full_thrust_accel(sim: Simulator) -> CheckResult:
    states = _rollout(
        sim,
        _single(sim, pos=(0.0, 0.0, 1.0), rotor_speed=(800.0,) * 4),
        torch.full((1, 4), 800.0, dtype=sim.dtype),
        10,
    )
    accel = float(states[-1].vel[0, 2] - states[0].vel[0, 2]) / (10 * sim.config.dt)
    return _check("full thrust: vertical acceleration at 800 rad/s [m/s^2]", accel, 20.8, 0.2)


def _rate_after_one_step(sim: Simulator, speeds: tuple[float, ...], axis: int) -> float:
    start = _single(sim, pos=(0.0, 0.0, 5.0), rotor_speed=speeds)
    end = sim.step(start, torch.tensor([speeds], dtype=sim.dtype))
    return float(end.omega[0, axis])


def _sign_checks(sim: Simulator) -> list[CheckResult]:
    """Rates after one step from differential rotor speeds, against tau / I * dt from SPEC §1's formulas."""
    v, dt = sim.vehicle, sim.config.dt
    w = v.hover_rotor_speed
    fast = w + 50.0
    d_thrust = v.motor_constant * (fast**2 - w**2)
    roll = v.arm_length * d_thrust / v.inertia[0] * dt
    pitch = -v.arm_length * d_thrust / v.inertia[1] * dt
    yaw = -v.moment_constant * 2 * d_thrust / v.inertia[2] * dt
    results = [
        _check(
            "signs: +y rotor faster -> roll rate [rad/s]",
            _rate_after_one_step(sim, (w, fast, w, w), 0),
            roll,
            0.05 * abs(roll),
        ),
        _check(
            "signs: +x rotor faster -> pitch rate [rad/s]",
            _rate_after_one_step(sim, (fast, w, w, w), 1),
            pitch,
            0.05 * abs(pitch),
        ),
        _check(
            "signs: ccw rotors (1, 3) faster -> yaw rate [rad/s]",
            _rate_after_one_step(sim, (w, fast, w, fast), 2),
            yaw,
            0.05 * abs(yaw),
        ),
    ]
    # Rotor drag: at 2 m/s along x with rotors at hover, a_x = -4 c_d w v / m (no rotation yet).
    start = _single(sim, pos=(0.0, 0.0, 5.0), vel=(2.0, 0.0, 0.0), rotor_speed=(w,) * 4)
    end = sim.step(start, torch.full((1, 4), w, dtype=sim.dtype))
    accel = float(end.vel[0, 0] - 2.0) / dt
    expected = -4 * v.rotor_drag_coefficient * w * 2.0 / v.mass
    results.append(
        _check("signs: rotor drag vs +x velocity, a_x [m/s^2]", accel, expected, 0.05 * abs(expected))
    )
    return results


def _ground(sim: Simulator) -> list[CheckResult]:
    steps = round(2.0 / sim.config.dt)
    states = _rollout(sim, _single(sim, pos=(0.0, 0.0, 0.5)), torch.zeros(1, 4, dtype=sim.dtype), steps)
    z = np.array([float(s.pos[0, 2]) for s in states])
    first_contact = int(np.argmax(z <= 1e-9)) if (z <= 1e-9).any() else len(z)
    after = z[first_contact:] if first_contact < len(z) else np.array([math.inf])
    return [
        _check("ground: penetration below z = 0 [m]", float(max(0.0, -z.min())), 0.0, 1e-3),
        _check("ground: rise after first contact (bounce) [m]", float(after.max()), 0.0, 1e-3),
        _check("ground: z at rest after 2 s [m]", float(z[-1]), 0.0, 1e-3),
    ]


def _random_start(rng: np.random.Generator, w: float) -> dict[str, np.ndarray]:
    tilt = rng.uniform(0.0, math.radians(30.0))
    direction = rng.uniform(-math.pi, math.pi)
    roll, pitch = tilt * math.cos(direction), tilt * math.sin(direction)
    yaw = rng.uniform(-math.pi, math.pi)
    quat = quat_from_euler(*(torch.tensor(a, dtype=torch.float64) for a in (roll, pitch, yaw))).numpy()
    return {
        "pos": np.array([0.0, 0.0, 100.0]),  # high enough that the ground never matters in 2 s
        "quat": quat,
        "vel": np.zeros(3),
        "omega": np.zeros(3),
        "rotor_speed": np.full(4, w),
    }


def sim2sim_scenarios(vehicle: VehicleConfig, dt: float, count: int = 20, seed: int = 0) -> dict[str, list]:
    """The command sequences of the sim2sim check: name -> list of (start dict, commands (K, 4))."""
    rng = np.random.default_rng(seed)
    w = vehicle.hover_rotor_speed
    k = round(2.0 / dt)
    level = _random_start(np.random.default_rng(1), w) | {"quat": np.array([1.0, 0.0, 0.0, 0.0])}
    hover = np.full((k, 4), w)
    steps = []
    # Collective +-10 %, roll, pitch and yaw steps, a quarter of the way into the 2 s.
    patterns = (
        (1.1,) * 4,
        (0.9,) * 4,
        (1.0, 1.05, 1.0, 0.95),
        (1.05, 1.0, 0.95, 1.0),
        (1.05, 0.95, 1.05, 0.95),
    )
    for pattern in patterns:
        cmd = hover.copy()
        cmd[k // 4 :] = w * np.array(pattern)
        steps.append((level, cmd))
    randoms = [(_random_start(rng, w), w * rng.uniform(0.8, 1.2, size=(k, 4))) for _ in range(count)]
    held = [(_random_start(rng, w), np.repeat(w * rng.uniform(0.8, 1.2, size=(k // 10, 4)), 10, axis=0))
            for _ in range(count)]  # fmt: skip
    return {"hover": [(level, hover)], "step inputs": steps, "random": randoms, "random held 0.1 s": held}


def sim2sim_errors(vehicle: VehicleConfig, sim_config: SimConfig, scenarios: list) -> tuple[float, float]:
    """Max position error (m) and attitude error (deg) after 2 s of ``sim_config`` against MuJoCo."""
    from curiofly.validate.mujoco_reference import simulate_reference

    sim = Simulator(vehicle, sim_config)
    starts = [s for s, _ in scenarios]
    commands = torch.tensor(np.stack([c for _, c in scenarios], axis=1), dtype=sim.dtype)  # (K, S, 4)
    state = sim.initial_state(
        len(scenarios), **{key: torch.tensor(np.stack([s[key] for s in starts])) for key in starts[0]}
    )
    for command in commands:
        state = sim.step(state, command)
    pos_err, att_err = 0.0, 0.0
    for i, (start, cmd) in enumerate(scenarios):
        ref = simulate_reference(vehicle, cmd, control_dt=sim_config.dt, **start)
        pos_err = max(pos_err, float(np.linalg.norm(state.pos[i].double().numpy() - ref["pos"][-1])))
        angle = quat_angle(state.quat[i].double(), torch.tensor(ref["quat"][-1]))
        att_err = max(att_err, math.degrees(float(angle)))
    return pos_err, att_err


def _sim2sim(vehicle: VehicleConfig, sim_config: SimConfig, count: int) -> list[CheckResult]:
    results = []
    for name, scenarios in sim2sim_scenarios(vehicle, sim_config.dt, count).items():
        pos_err, att_err = sim2sim_errors(vehicle, sim_config, scenarios)
        label = f"sim2sim vs MuJoCo 1 ms, {name} ({len(scenarios)} x 2 s)"
        results.append(_check(f"{label}: position error [m]", pos_err, 0.0, 0.02))
        results.append(_check(f"{label}: attitude error [deg]", att_err, 0.0, 1.0))
    return results


def run_checks(
    vehicle: VehicleConfig | None = None,
    sim_config: SimConfig | None = None,
    mujoco: bool = True,
    sim2sim_count: int = 20,
) -> list[CheckResult]:
    """Run every check with the given (default) vehicle and simulator configuration.

    ``sim2sim_count`` random sequences of each random kind are flown against MuJoCo (SPEC: 20).
    """
    vehicle = vehicle or VehicleConfig()
    sim_config = sim_config or SimConfig()
    sim = Simulator(vehicle, sim_config)
    groups: list[Callable[[], list[CheckResult]]] = [
        lambda: [_hover(sim), _free_fall(sim), _full_thrust_motor(sim), _full_thrust_accel(sim)],
        lambda: _sign_checks(sim),
        lambda: _ground(sim),
    ]
    if mujoco:
        groups.append(lambda: _sim2sim(vehicle, sim_config, sim2sim_count))
    return [result for group in groups for result in group()]


def _table(results: list[CheckResult]) -> str:
    width = max(len(r.name) for r in results)
    lines = [f"{'check':<{width}}  {'value':>12}  {'expected':>12}  {'tolerance':>10}  result"]
    for r in results:
        verdict = "PASS" if r.passed else "FAIL"
        lines.append(
            f"{r.name:<{width}}  {r.value:>12.5g}  {r.expected:>12.5g}  {r.tolerance:>10.3g}  {verdict}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of `curiofly validate physics`; exit status 1 when a check fails."""
    parser = OneLineErrorParser(
        prog="curiofly validate physics",
        description="Check the simulator against SPEC §1's derived values and against a MuJoCo reference "
        "(a free body with the same rotor model stepped at 1 ms).",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object on the last line")
    parser.add_argument("--no-mujoco", action="store_true", help="skip the sim2sim checks against MuJoCo")
    parser.add_argument(
        "--integrator",
        choices=("rk4", "euler"),
        default=SimConfig.integrator,
        help="integrator to check (default: %(default)s)",
    )
    parser.add_argument(
        "--substeps",
        type=int,
        default=SimConfig.substeps,
        help="integration substeps per 10 ms control step (default: %(default)s)",
    )
    parser.add_argument(
        "--motor-substeps",
        type=int,
        default=SimConfig.motor_substeps,
        help="motor-model steps per control step; 1 = RotorS basic.world's 10 ms (default: %(default)s)",
    )
    parser.add_argument(
        "--dtype",
        choices=("float32", "float64"),
        default=SimConfig.dtype,
        help="state precision (default: %(default)s)",
    )
    parser.add_argument(
        "--mass",
        type=float,
        default=VehicleConfig.mass,
        help="vehicle mass in kg (default: %(default)s; Gazebo flew 0.731)",
    )
    args = parser.parse_or_status(argv)
    if isinstance(args, int):
        return args
    steps = {"substeps": args.substeps, "motor_substeps": args.motor_substeps}
    sim_config = SimConfig(integrator=args.integrator, dtype=args.dtype, **steps)
    vehicle = VehicleConfig(mass=args.mass)
    if vehicle.mass != VehicleConfig.mass:
        print("note: the full-thrust acceleration check expects 20.8 m/s^2, SPEC's value at 0.716 kg")
    results = run_checks(vehicle, sim_config, mujoco=not args.no_mujoco)
    passed = all(r.passed for r in results)
    print(_table(results))
    print(
        f"\n{sum(r.passed for r in results)}/{len(results)} checks passed ({sim_config.integrator}, "
        f"{sim_config.substeps} substep(s), {sim_config.dtype})"
    )
    if args.json:
        print(json.dumps({"passed": passed, "checks": [asdict(r) for r in results]}))
    return 0 if passed else 1
