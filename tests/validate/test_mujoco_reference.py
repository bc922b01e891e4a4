"""The independent MuJoCo reference (curiofly.validate.mujoco_reference) and our simulator against it."""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys

import numpy as np
import pytest
import torch

from curiofly.config import SimConfig, VehicleConfig
from curiofly.dynamics import Simulator
from curiofly.validate import mujoco_reference
from curiofly.validate.mujoco_reference import motor_update, rotor_wrench, simulate_reference

needs_mujoco = pytest.mark.skipif(importlib.util.find_spec("mujoco") is None, reason="mujoco not installed")

VEHICLE = VehicleConfig()
HOVER = VEHICLE.hover_rotor_speed
LEVEL = (1.0, 0.0, 0.0, 0.0)


def fly(commands: np.ndarray, **state: object) -> dict[str, np.ndarray]:
    """The reference from rest at z = 20 m, level, rotors at hover speed, unless ``state`` says otherwise."""
    initial = {"pos": (0.0, 0.0, 20.0), "quat": LEVEL, "vel": np.zeros(3), "omega": np.zeros(3)}
    initial["rotor_speed"] = np.full(4, HOVER)
    initial.update(state)
    return simulate_reference(VEHICLE, np.asarray(commands, dtype=np.float64), **initial)


def attitude_error_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle of the rotation between unit quaternions a and b (..., 4), degrees (atan2: exact near 0)."""
    w = np.sum(a * b, axis=-1)
    vec = a[..., :1] * b[..., 1:] - b[..., :1] * a[..., 1:] - np.cross(a[..., 1:], b[..., 1:])
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(vec, axis=-1), np.abs(w)))


# ---------------------------------------------------------------------------------------------- physics


@needs_mujoco
def test_hover_from_rest_stays_put_for_two_seconds() -> None:
    out = fly(np.full((200, 4), HOVER))
    assert np.abs(out["pos"] - (0.0, 0.0, 20.0)).max() < 1e-3
    assert attitude_error_deg(out["quat"], np.array(LEVEL)).max() < 1e-6
    np.testing.assert_allclose(out["rotor_speed"], HOVER, rtol=1e-12)


@needs_mujoco
def test_free_fall_for_one_second_matches_half_g_t_squared() -> None:
    out = fly(np.zeros((100, 4)), rotor_speed=np.zeros(4))
    assert abs(out["pos"][-1, 2] - (20.0 - VEHICLE.gravity / 2.0)) < 1e-3
    assert abs(out["vel"][-1, 2] + VEHICLE.gravity) < 1e-9
    np.testing.assert_allclose(out["pos"][:, :2], 0.0, atol=1e-12)


@needs_mujoco
def test_full_thrust_follows_the_exact_motor_filter_and_accelerates_at_20_8() -> None:
    start = 453.0
    out = fly(np.full((40, 4), 800.0), rotor_speed=np.full(4, start))
    # Always spinning up, so every 1 ms step uses tau_up: w_k = 800 - (800 - w_0) alpha^(10 k).
    alpha = math.exp(-0.001 / VEHICLE.time_constant_up)
    expected = 800.0 - (800.0 - start) * alpha ** (10.0 * np.arange(41))
    np.testing.assert_allclose(out["rotor_speed"], np.repeat(expected[:, None], 4, axis=1), rtol=1e-12)
    acc = np.diff(out["vel"][:, 2]) / 0.01  # (40,) mean vertical acceleration per control step
    assert acc[-1] == pytest.approx(20.8, abs=0.05)  # SPEC §1; the motor settled after 0.4 s
    assert acc[0] < acc[-1]  # the first step still flies on lagged speeds


def _rates_after(delta: tuple[float, float, float, float], steps: int = 5) -> np.ndarray:
    """Body rates after ``steps`` control steps of hover plus ``delta`` (rad/s per rotor), from rest."""
    command = np.full((steps, 4), HOVER) + np.asarray(delta)
    return fly(command)["omega"][-1]


@needs_mujoco
def test_rotor_1_on_plus_y_faster_rolls_positive() -> None:
    p, q, r = _rates_after((0.0, 20.0, 0.0, 0.0))
    assert p > 0.1 and abs(q) < 0.01 * p and -0.2 * p < r < 0  # r: rotor 1 is ccw, q: gyroscopic


@needs_mujoco
def test_rotor_0_on_plus_x_faster_pitches_negative() -> None:
    p, q, r = _rates_after((20.0, 0.0, 0.0, 0.0))
    assert q < -0.1 and abs(p) < 0.01 * abs(q) and 0 < r < 0.2 * abs(q)  # r: rotor 0 is cw


@needs_mujoco
def test_ccw_rotors_1_and_3_faster_yaw_negative() -> None:
    p, q, r = _rates_after((0.0, 20.0, 0.0, 20.0))
    assert r < -0.01 and abs(p) < 1e-9 and abs(q) < 1e-9


@needs_mujoco
def test_rotor_drag_opposes_horizontal_velocity() -> None:
    still = fly(np.full((1, 4), HOVER), vel=np.zeros(3))
    moving = fly(np.full((1, 4), HOVER), vel=np.array([2.0, -1.0, 0.0]))
    dv = (moving["vel"][-1] - moving["vel"][0]) - (still["vel"][-1] - still["vel"][0])
    # Level, so v is in the rotor plane: a = -4 |w| c_d v / m over 10 ms (v barely changes).
    expected = (
        -4.0 * HOVER * VEHICLE.rotor_drag_coefficient * np.array([2.0, -1.0, 0.0]) / VEHICLE.mass * 0.01
    )
    np.testing.assert_allclose(dv, expected, rtol=2e-2, atol=1e-6)
    assert dv[0] < 0 < dv[1]


def test_rotor_wrench_matches_hand_computed_values() -> None:
    # Level, at rest, only rotor 1 (+y, ccw) spinning at 500 rad/s: thrust T along z at (0, L, h).
    thrust = VEHICLE.motor_constant * 500.0**2
    force, torque = rotor_wrench(
        VEHICLE, np.eye(3), np.zeros(3), np.zeros(3), np.array([0.0, 500.0, 0.0, 0.0])
    )
    np.testing.assert_allclose(force, (0.0, 0.0, thrust), atol=1e-15)
    np.testing.assert_allclose(torque, (VEHICLE.arm_length * thrust, 0.0, -VEHICLE.moment_constant * thrust))
    # Moving along +x at 1 m/s with all rotors at w: drag -4 w c_d at the hubs (0.01 m up), rolling moment.
    w = 400.0
    force, torque = rotor_wrench(VEHICLE, np.eye(3), np.array([1.0, 0.0, 0.0]), np.zeros(3), np.full(4, w))
    drag = 4.0 * w * VEHICLE.rotor_drag_coefficient
    np.testing.assert_allclose(force, (-drag, 0.0, 4.0 * VEHICLE.motor_constant * w**2))
    roll = 4.0 * w * VEHICLE.rolling_moment_coefficient
    np.testing.assert_allclose(torque, (-roll, -VEHICLE.rotor_height * drag, 0.0), atol=1e-15)


def test_motor_update_is_asymmetric_and_clamps_the_command() -> None:
    speed = np.array([100.0, 500.0, 300.0, 300.0])
    command = np.array([200.0, 400.0, 900.0, -5.0])
    up, down = math.exp(-0.01 / 0.0125), math.exp(-0.01 / 0.025)
    assert (round(up, 3), round(down, 3)) == (0.449, 0.670)  # SPEC §1 at dt = 0.01 s
    expected = [
        up * 100 + (1 - up) * 200,
        down * 500 + (1 - down) * 400,
        up * 300 + (1 - up) * 838.0,
        down * 300,
    ]
    np.testing.assert_allclose(motor_update(VEHICLE, speed, command, 0.01), expected)


# ------------------------------------------------------------------------------------------- agreement


def _random_attitude(rng: np.random.Generator, max_tilt_deg: float) -> np.ndarray:
    """Yaw uniform, then a tilt up to ``max_tilt_deg`` about a random horizontal axis: (w, x, y, z)."""
    yaw = rng.uniform(-math.pi, math.pi)
    q_yaw = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    axis = rng.normal(size=2)
    axis /= np.linalg.norm(axis)
    tilt = math.radians(max_tilt_deg) * rng.uniform()
    q_tilt = np.array([math.cos(tilt / 2), *(math.sin(tilt / 2) * axis), 0.0])
    w1, x1, y1, z1 = q_tilt
    w2, x2, y2, z2 = q_yaw
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


@needs_mujoco
def test_simulator_at_1ms_rk4_float64_agrees_with_the_reference_after_two_seconds() -> None:
    rng = np.random.default_rng(20240611)
    n, steps = 3, 200
    commands = HOVER * rng.uniform(0.8, 1.2, size=(n, steps, 4))
    commands[-1] = np.repeat(commands[-1, ::10], 10, axis=0)  # one sequence held for 10 control steps
    initial = {
        "pos": np.tile((0.0, 0.0, 20.0), (n, 1)),
        "quat": np.stack([_random_attitude(rng, 30.0) for _ in range(n)]),
        "vel": rng.normal(scale=0.5, size=(n, 3)),  # exercises rotor drag and the rolling moment
        "omega": rng.normal(scale=0.5, size=(n, 3)),
        "rotor_speed": HOVER * rng.uniform(0.9, 1.1, size=(n, 4)),
    }
    sim = Simulator(VEHICLE, SimConfig(substeps=10, integrator="rk4", dtype="float64"))
    state = sim.initial_state(n, **{k: torch.from_numpy(v) for k, v in initial.items()})
    for k in range(steps):
        state = sim.step(state, torch.from_numpy(commands[:, k]))
    for i in range(n):
        ref = simulate_reference(VEHICLE, commands[i], **{k: v[i] for k, v in initial.items()})
        # Both are classic RK4 at 1 ms with the same lagged rotor speeds: they agree to ~1e-11 m, ~1e-10 deg.
        # The bounds leave room for rounding only: the former float32 motor gain (torch.where on Python
        # floats) already gave 6e-7 m and a 3e-8 relative rotor speed error, and fails them.
        assert np.abs(state.pos[i].numpy() - ref["pos"][-1]).max() < 1e-7
        assert np.abs(state.vel[i].numpy() - ref["vel"][-1]).max() < 1e-7
        assert attitude_error_deg(state.quat[i].numpy(), ref["quat"][-1]) < 1e-5
        assert np.abs(state.omega[i].numpy() - ref["omega"][-1]).max() < 1e-7
        np.testing.assert_allclose(state.rotor_speed[i].numpy(), ref["rotor_speed"][-1], rtol=1e-10)
        assert np.linalg.norm(ref["pos"][-1] - ref["pos"][0]) > 0.5  # it really flew somewhere
        assert ref["pos"][:, 2].min() > 1.0  # never near the ground (ours has one, MuJoCo not)


# ------------------------------------------------------------------------------------------- interface


@needs_mujoco
def test_result_has_k_plus_one_boundary_samples_starting_at_the_initial_state() -> None:
    quat = np.array([2.0, 0.0, 0.0, 0.0])  # normalised on the way in
    out = fly(np.full((3, 4), HOVER), quat=quat, vel=np.array([0.1, 0.2, 0.3]))
    assert sorted(out) == ["omega", "pos", "quat", "rotor_speed", "vel"]
    assert {k: v.shape for k, v in out.items()} == {
        "pos": (4, 3),
        "quat": (4, 4),
        "vel": (4, 3),
        "omega": (4, 3),
        "rotor_speed": (4, 4),
    }
    np.testing.assert_array_equal(out["quat"][0], LEVEL)
    np.testing.assert_array_equal(out["vel"][0], (0.1, 0.2, 0.3))


@needs_mujoco
def test_the_control_callback_is_restored() -> None:
    import mujoco

    before = mujoco.get_mjcb_control()
    fly(np.full((1, 4), HOVER))
    assert mujoco.get_mjcb_control() is before


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"commands": np.zeros((3, 3))}, r"commands must have shape \(K, 4\)"),
        ({"commands": np.zeros(4)}, r"commands must have shape \(K, 4\)"),
        ({"commands": np.full((2, 4), np.nan)}, "non-finite"),
        ({"pos": np.zeros(2)}, r"pos must have shape \(3,\)"),
        ({"quat": np.zeros(3)}, r"quat must have shape \(4,\)"),
        ({"quat": np.zeros(4)}, "nonzero"),
        ({"vel": np.array([0.0, np.inf, 0.0])}, "non-finite"),
        ({"omega": np.zeros((1, 3))}, r"omega must have shape \(3,\)"),
        ({"rotor_speed": np.zeros(3)}, r"rotor_speed must have shape \(4,\)"),
        ({"rotor_speed": -np.ones(4)}, ">= 0"),
        ({"control_dt": 0.0105}, "whole multiple"),
        ({"control_dt": 0.0005}, "whole multiple"),
        ({"physics_dt": -0.001}, "physics_dt must be"),
    ],
)
def test_bad_inputs_raise_value_error_naming_the_expected_shape(change: dict, message: str) -> None:
    args = {
        "commands": np.zeros((2, 4)),
        "pos": np.zeros(3),
        "quat": np.array(LEVEL),
        "vel": np.zeros(3),
        "omega": np.zeros(3),
        "rotor_speed": np.zeros(4),
    }
    args.update(change)
    commands = args.pop("commands")
    with pytest.raises(ValueError, match=message):
        simulate_reference(VEHICLE, commands, **args)


def test_importing_curiofly_does_not_need_mujoco() -> None:
    code = (
        "import sys, curiofly, curiofly.config, curiofly.dynamics, curiofly.validate.mujoco_reference; "
        "assert 'mujoco' not in sys.modules, 'mujoco was imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_missing_mujoco_raises_import_error_with_the_install_hint(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "mujoco", None)  # makes `import mujoco` raise ImportError
    with pytest.raises(ImportError, match=r"pip install 'curiofly\[mujoco\]'"):
        mujoco_reference.build_model(VEHICLE)
