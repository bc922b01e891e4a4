"""Every named physics check of `curiofly validate physics` passes with the default configuration."""

import pytest

from curiofly.config import SimConfig
from curiofly.validate.physics import run_checks


def test_all_checks_pass_with_default_config_including_mujoco() -> None:
    results = run_checks(mujoco=True, sim2sim_count=4)  # the CLI flies 20 of each random kind
    assert len(results) == 19
    assert sum("sim2sim" in r.name for r in results) == 8
    failed = [r for r in results if not r.passed]
    assert not failed, failed


def test_analytic_checks_pass_in_float64() -> None:
    results = run_checks(sim_config=SimConfig(dtype="float64"), mujoco=False)
    assert len(results) == 11
    failed = [r for r in results if not r.passed]
    assert not failed, failed


def test_sim2sim_catches_the_lag_of_a_coarse_motor_model() -> None:
    """With the motor stepped at 10 ms (RotorS's basic.world) the step response lags the 1 ms reference."""
    results = run_checks(sim_config=SimConfig(motor_substeps=1), mujoco=True, sim2sim_count=1)
    failed = {r.name for r in results if not r.passed}
    assert any("sim2sim" in name and "step inputs" in name for name in failed)


def test_checks_can_fail() -> None:
    """Semi-implicit Euler at 5 ms loses g h T / 2 = 24.5 mm in a 1 s free fall: the check must catch it."""
    results = {
        r.name: r for r in run_checks(sim_config=SimConfig(integrator="euler", substeps=2), mujoco=False)
    }
    free_fall = results["free fall: z(1 s) [m]"]
    assert not free_fall.passed
    assert free_fall.expected - free_fall.value == pytest.approx(9.8 * 0.005 / 2, rel=0.05)
