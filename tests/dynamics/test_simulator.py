"""Invariants and golden values of the batched simulator (SPEC §1)."""

import math

import pytest
import torch

from curiofly.config import SimConfig, VehicleConfig
from curiofly.dynamics import Simulator
from curiofly.dynamics.rotations import euler_from_quat, quat_from_euler, quat_to_rotmat, rotmat_from_euler


def random_commands(steps: int, n: int, seed: int, dtype=torch.float32) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    hover = VehicleConfig().hover_rotor_speed
    return hover * (0.8 + 0.4 * torch.rand(steps, n, 4, generator=gen, dtype=dtype))  # (K, N, 4)


def high_start(sim: Simulator, n: int, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    tilt = (torch.rand(n, 2, generator=gen, dtype=torch.float64) - 0.5) * math.radians(60)
    quat = quat_from_euler(tilt[:, 0], tilt[:, 1], torch.rand(n, generator=gen, dtype=torch.float64) * 6)
    pos = torch.tensor([[0.0, 0.0, 100.0]]).repeat(n, 1)
    hover = torch.full((n, 4), sim.vehicle.hover_rotor_speed)
    return sim.initial_state(n, pos=pos, quat=quat, rotor_speed=hover)


def test_hover_speed_golden_values() -> None:
    assert VehicleConfig().hover_rotor_speed == pytest.approx(453.0, abs=0.05)
    assert VehicleConfig(mass=0.731).hover_rotor_speed == pytest.approx(457.7, abs=0.05)


@pytest.mark.parametrize(("speed", "acceleration"), [(800.0, 20.8), (150.0, -8.7)])
def test_four_rotors_at_a_steady_speed_accelerate_as_spec_says(speed: float, acceleration: float) -> None:
    """SPEC §1: 4 x 800 rad/s give 21.88 N, +20.8 m/s^2 at 0.716 kg; 4 x 150 rad/s give 0.77 N, -8.7."""
    sim = Simulator(sim=SimConfig(dtype="float64"))
    state = sim.initial_state(1, pos=torch.tensor([[0.0, 0.0, 50.0]]), rotor_speed=torch.full((1, 4), speed))
    state = sim.step(state, torch.full((1, 4), speed, dtype=torch.float64))
    assert float(state.vel[0, 2]) / 0.01 == pytest.approx(acceleration, abs=0.05)


def test_motor_filter_alpha_at_10_ms_is_0_449_up_and_0_670_down() -> None:
    """SPEC §1's derived check, read off the simulator with the motor stepped once per 10 ms."""
    sim = Simulator(sim=SimConfig(motor_substeps=1, dtype="float64"))
    up = sim.step(sim.initial_state(1, pos=torch.tensor([[0.0, 0.0, 50.0]])), torch.full((1, 4), 800.0))
    assert 1 - float(up.rotor_speed[0, 0]) / 800.0 == pytest.approx(0.449, abs=1e-3)  # w = (1 - a) 800
    start = sim.initial_state(1, pos=torch.tensor([[0.0, 0.0, 50.0]]), rotor_speed=torch.full((1, 4), 800.0))
    down = sim.step(start, torch.full((1, 4), 200.0))
    assert (float(down.rotor_speed[0, 0]) - 200.0) / 600.0 == pytest.approx(0.670, abs=1e-3)


def test_motor_filter_down_uses_slow_time_constant() -> None:
    sim = Simulator(sim=SimConfig(dtype="float64"))
    state = sim.initial_state(1, pos=torch.tensor([[0.0, 0.0, 5.0]]), rotor_speed=torch.full((1, 4), 800.0))
    state = sim.step(state, torch.full((1, 4), 200.0, dtype=torch.float64))
    alpha = math.exp(-0.01 / 0.025)  # the exact discretisation: a 1 ms motor step ten times is the same
    assert float(state.rotor_speed[0, 0]) == pytest.approx(alpha * 800 + (1 - alpha) * 200, rel=1e-9)


def test_command_clamped_to_max_rotor_speed() -> None:
    sim = Simulator(sim=SimConfig(dtype="float64"))
    state = sim.initial_state(1, pos=torch.tensor([[0.0, 0.0, 5.0]]), rotor_speed=torch.full((1, 4), 838.0))
    state = sim.step(state, torch.full((1, 4), 2000.0, dtype=torch.float64))
    assert float(state.rotor_speed.max()) == pytest.approx(838.0)


def test_force_lags_motor_update_by_one_motor_step() -> None:
    """RotorS computes thrust from the speed before each motor update: from rest, the first motor step
    (1 ms by default; the whole 10 ms control step with motor_substeps=1) is a free fall."""
    kf, m, g = VehicleConfig().motor_constant, VehicleConfig().mass, 9.8
    for motor_substeps in (1, 10):
        sim = Simulator(sim=SimConfig(motor_substeps=motor_substeps, dtype="float64"))
        state = sim.initial_state(1, pos=torch.tensor([[0.0, 0.0, 5.0]]))
        state = sim.step(state, torch.full((1, 4), 800.0, dtype=torch.float64))
        step = 0.01 / motor_substeps
        a = math.exp(-step / 0.0125)
        speeds = [800.0 * (1 - a**k) for k in range(motor_substeps)]  # w_k before update k
        expected = sum((4 * kf * w**2 / m - g) * step for w in speeds)
        assert float(state.vel[0, 2]) == pytest.approx(expected, rel=1e-6)
        assert float(state.rotor_speed[0, 0]) == pytest.approx(800.0 * (1 - math.exp(-0.01 / 0.0125)))


def test_quaternion_stays_unit_eager() -> None:
    sim = Simulator()
    state = high_start(sim, 8)
    for command in random_commands(2000, 8, seed=1):
        state = sim.step(state, command)
    assert float((state.quat.norm(dim=-1) - 1).abs().max()) < 1e-5


def test_quaternion_stays_unit_over_1e5_steps_compiled() -> None:
    """10^5 control steps (1000 s) of random commands, on the fused path."""
    sim = Simulator(sim=SimConfig(compile=True))
    state = high_start(sim, 8)
    gen = torch.Generator().manual_seed(3)
    hover = sim.vehicle.hover_rotor_speed
    for _ in range(1000):
        block = hover * (0.8 + 0.4 * torch.rand(100, 8, 4, generator=gen))
        for command in block:
            state = sim.step_unchecked(state, command)
    assert bool(torch.isfinite(state.quat).all())
    assert float((state.quat.norm(dim=-1) - 1).abs().max()) < 1e-5


def test_compiled_matches_eager() -> None:
    eager, fused = Simulator(), Simulator(sim=SimConfig(compile=True))
    a, b = high_start(eager, 4), high_start(fused, 4)
    for command in random_commands(100, 4, seed=2):
        a, b = eager.step(a, command), fused.step(b, command)
    torch.testing.assert_close(a.pos, b.pos, atol=1e-4, rtol=1e-5)
    torch.testing.assert_close(a.quat, b.quat, atol=1e-5, rtol=1e-5)


def test_float32_agrees_with_float64() -> None:
    s32, s64 = Simulator(), Simulator(sim=SimConfig(dtype="float64"))
    a, b = high_start(s32, 4), high_start(s64, 4)
    for command in random_commands(200, 4, seed=4, dtype=torch.float64):
        a, b = s32.step(a, command.float()), s64.step(b, command)
    assert float((a.pos.double() - b.pos).norm(dim=-1).max()) < 1e-3
    assert float((a.quat.double() - b.quat).abs().max()) < 1e-4


def test_same_inputs_same_trajectory() -> None:
    runs = []
    for _ in range(2):
        sim = Simulator()
        state = high_start(sim, 4, seed=7)
        for command in random_commands(100, 4, seed=8):
            state = sim.step(state, command)
        runs.append(state)
    for x, y in zip(runs[0], runs[1], strict=True):
        assert torch.equal(x, y)


def test_batch_copies_are_independent() -> None:
    """Copy i of a batch follows the same trajectory as the same vehicle simulated alone."""
    sim = Simulator(sim=SimConfig(dtype="float64"))
    batch = high_start(sim, 3, seed=5)
    single = sim.initial_state(1, *(x[1:2] for x in batch))
    commands = random_commands(50, 3, seed=6, dtype=torch.float64)
    for command in commands:
        batch, single = sim.step(batch, command), sim.step(single, command[1:2])
    torch.testing.assert_close(batch.pos[1:2], single.pos)


def test_rk4_error_is_fourth_order() -> None:
    """Halving the substep cuts the RK4 error against a fine solution by about 2^4."""

    def final_pos(substeps: int) -> torch.Tensor:
        sim = Simulator(sim=SimConfig(substeps=substeps, motor_substeps=64, dtype="float64"))
        state = high_start(sim, 1, seed=9)
        # Rotors start at the command, so the motor lag plays no part: only the rigid body is integrated.
        command = torch.tensor([[480.0, 430.0, 470.0, 440.0]], dtype=torch.float64)
        state = state._replace(
            omega=torch.tensor([[3.0, -2.0, 1.0]], dtype=torch.float64), rotor_speed=command
        )
        for _ in range(50):
            state = sim.step(state, command)
        return state.quat

    fine, coarse, finer = final_pos(64), final_pos(1), final_pos(2)
    ratio = float((coarse - fine).norm() / (finer - fine).norm())
    assert 8 < ratio < 40


@pytest.mark.parametrize(
    "bad", [torch.zeros(2, 4), torch.zeros(3, 3), torch.zeros(3), torch.full((3, 4), float("nan"))]
)
def test_bad_command_raises_with_expected_shape(bad: torch.Tensor) -> None:
    sim = Simulator()
    state = sim.initial_state(3)
    with pytest.raises(ValueError, match=r"\(3, 4\)"):
        sim.step(state, bad)


@pytest.mark.parametrize(
    ("field", "value"),
    [("mass", -1.0), ("inertia", (0.007, 0.0, 0.012)), ("time_constant_up", 0.0), ("gravity", float("nan"))],
)
def test_bad_vehicle_config_names_field(field: str, value) -> None:
    with pytest.raises(ValueError, match=field):
        VehicleConfig(**{field: value})


@pytest.mark.parametrize(("field", "value"), [("substeps", 0), ("dt", -0.01), ("integrator", "leapfrog")])
def test_bad_sim_config_names_field(field: str, value) -> None:
    with pytest.raises(ValueError, match=field):
        SimConfig(**{field: value})


def test_rotations_round_trip() -> None:
    gen = torch.Generator().manual_seed(0)
    roll, pitch, yaw = ((torch.rand(100, generator=gen, dtype=torch.float64) - 0.5) * s for s in (3, 3, 6))
    quat = quat_from_euler(roll, pitch, yaw)
    torch.testing.assert_close(quat_to_rotmat(quat), rotmat_from_euler(roll, pitch, yaw))
    for got, want in zip(euler_from_quat(quat), (roll, pitch, yaw), strict=True):
        torch.testing.assert_close(got, want)


def test_motor_substeps_equal_substeps_is_the_plain_lagged_model() -> None:
    """At one motor step per integration step, the forcing is exactly the speed before the update."""
    sim = Simulator(sim=SimConfig(substeps=2, motor_substeps=2, dtype="float64"))
    start = sim.initial_state(1, pos=torch.tensor([[0.0, 0.0, 5.0]]))
    state = sim.step(start, torch.full((1, 4), 800.0, dtype=torch.float64))
    # First 5 ms: rotors at 0 (free fall); second 5 ms: thrust of w_1 = 800 (1 - exp(-0.005 / 0.0125)).
    w1 = 800.0 * (1 - math.exp(-0.005 / 0.0125))
    accel = 4 * VehicleConfig().motor_constant * w1**2 / VehicleConfig().mass - 9.8
    assert float(state.vel[0, 2]) == pytest.approx(-9.8 * 0.005 + accel * 0.005, rel=1e-9)


def test_motor_substeps_must_divide() -> None:
    with pytest.raises(ValueError, match="motor_substeps"):
        SimConfig(substeps=3, motor_substeps=10)
