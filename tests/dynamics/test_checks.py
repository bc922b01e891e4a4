"""Every named physics check of `curiofly validate physics` passes with the default configuration."""

import pytest

from curiofly.config import SimConfig
from curiofly.validate.physics import run_checks

CONFIGS = {
    "default float32": SimConfig(),
    "default float64": SimConfig(dtype="float64"),
}


@pytest.mark.parametrize("name", CONFIGS)
def test_all_checks_pass(name: str) -> None:
    results = run_checks(sim_config=CONFIGS[name], mujoco=False)
    assert len(results) == 11
    failed = [r for r in results if not r.passed]
    assert not failed, failed


def test_checks_can_fail() -> None:
    """Semi-implicit Euler at 5 ms loses g h T / 2 = 24.5 mm in a 1 s free fall: the check must catch it."""
    results = {
        r.name: r for r in run_checks(sim_config=SimConfig(integrator="euler", substeps=2), mujoco=False)
    }
    free_fall = results["free fall: z(1 s) [m]"]
    assert not free_fall.passed
    assert free_fall.expected - free_fall.value == pytest.approx(9.8 * 0.005 / 2, rel=0.05)
