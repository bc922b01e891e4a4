"""The motor command layer of SPEC §2: golden values, clipping, and its seeded OU noise."""

import math

import pytest
import torch

from curiofly.config import MotorLayerConfig
from curiofly.envs.motor_layer import MotorLayer


def run(layer: MotorLayer, action: torch.Tensor, steps: int) -> tuple[torch.Tensor, list[torch.Tensor]]:
    state = layer.initial_state(action.shape[0])
    commands = []
    for _ in range(steps):
        state, command = layer.step(state, action)
        commands.append(command)
    return state, commands


def test_filter_gain_is_0_16_at_100_hz() -> None:
    assert MotorLayerConfig().filter_gain(0.01) == pytest.approx(0.16)
    assert MotorLayerConfig().filter_gain(0.1) == 1.0


def test_steady_state_u_0_453_hovers_at_453_rad_s() -> None:
    layer = MotorLayer(MotorLayerConfig(noise_sigma=0.0), dtype=torch.float64)
    _, commands = run(layer, torch.full((1, 4), 2 * 0.453 - 1, dtype=torch.float64), 400)
    assert float(commands[-1][0, 0]) == pytest.approx(453.0, abs=1e-6)


def test_first_step_filters_sqrt_u() -> None:
    """s_1 = 0.16 sqrt(u); t = s^2 is tiny, so the speed command is clipped up to 150 rad/s."""
    layer = MotorLayer(MotorLayerConfig(noise_sigma=0.0), dtype=torch.float64)
    state, commands = run(layer, torch.full((1, 4), 0.5, dtype=torch.float64), 1)  # u = 0.75
    assert float(state.filtered[0, 0]) == pytest.approx(0.16 * math.sqrt(0.75))
    assert float(state.command[0, 0]) == pytest.approx(0.75)
    assert float(commands[0][0, 0]) == 150.0


def test_commands_stay_within_150_800_and_actions_are_clipped() -> None:
    layer = MotorLayer(MotorLayerConfig(noise_sigma=0.5), seed=3)
    _, commands = run(layer, torch.tensor([[5.0, -5.0, 1.0, -1.0]]), 200)
    stacked = torch.stack(commands)
    assert float(stacked.min()) == 150.0 and float(stacked.max()) == 800.0
    _, clipped = run(
        MotorLayer(MotorLayerConfig(noise_sigma=0.0)), torch.tensor([[5.0, -5.0, 1.0, -1.0]]), 50
    )
    assert float(clipped[-1][0, 0]) == float(clipped[-1][0, 2])  # a = 5 acts as a = 1


def test_same_seed_same_noise_other_seed_other_noise() -> None:
    action = torch.zeros(8, 4)
    a = run(MotorLayer(seed=1), action, 50)[0].noise
    b = run(MotorLayer(seed=1), action, 50)[0].noise
    c = run(MotorLayer(seed=2), action, 50)[0].noise
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


def test_ou_noise_has_the_stationary_spread_of_theta_and_sigma() -> None:
    """n <- (1 - theta) n + sigma w has stationary std sigma / sqrt(1 - (1 - theta)^2) = 0.0188."""
    state, _ = run(MotorLayer(seed=0), torch.zeros(4096, 4), 100)
    expected = 0.01 / math.sqrt(1 - 0.85**2)
    assert float(state.noise.std()) == pytest.approx(expected, rel=0.03)
    assert abs(float(state.noise.mean())) < 5e-4


def test_reset_where_zeroes_only_finished_copies() -> None:
    layer = MotorLayer()
    state, _ = run(layer, torch.ones(3, 4), 5)
    reset = layer.reset_where(state, torch.tensor([False, True, False]))
    assert float(reset.filtered[1].abs().sum()) == 0 and float(reset.noise[1].abs().sum()) == 0
    assert torch.equal(reset.filtered[0], state.filtered[0])


@pytest.mark.parametrize(
    ("field", "value"),
    [("damping_time", 0.0), ("noise_sigma", -1.0), ("min_speed", 900.0), ("noise_theta", 2.0)],
)
def test_bad_config_names_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        MotorLayerConfig(**{field: value})


def test_motor_noise_is_multiplied_by_u() -> None:
    """SPEC §2 step 3 by hand: t = s^2 + u n, n the OU state after its update (theta, sigma, one
    standard-normal draw), clipped to [0, 1]; then omega_cmd = 1000 t."""
    from curiofly.envs.motor_layer import MotorLayerState, motor_layer_step

    cfg = MotorLayerConfig(noise_sigma=0.1, noise_theta=0.15)
    state = MotorLayerState(
        filtered=torch.full((2, 4), 0.6, dtype=torch.float64),
        noise=torch.full((2, 4), 0.2, dtype=torch.float64),
        command=torch.zeros(2, 4, dtype=torch.float64),
    )
    action = torch.tensor([[-0.5] * 4, [0.5] * 4], dtype=torch.float64)  # u = 0.25 and 0.75
    white = torch.ones(2, 4, dtype=torch.float64)
    new, omega = motor_layer_step(state, action, white, cfg, 0.16)
    for row, u in enumerate((0.25, 0.75)):
        s = 0.6 + 0.16 * (math.sqrt(u) - 0.6)
        noise = 0.2 + 0.15 * (0.0 - 0.2) + 0.1 * 1.0  # 0.27
        assert float(new.noise[row, 0]) == pytest.approx(noise)
        assert float(omega[row, 0]) == pytest.approx(1000 * (s * s + u * noise))
