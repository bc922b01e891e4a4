"""The report's choices that do not need a grid: its default target arm and the arms' colours."""

from __future__ import annotations

import pytest


def test_the_default_target_is_ppo_hcm_else_the_grids_first_arm() -> None:
    from curiofly.report.report import default_target

    assert default_target(["ppo", "ppo-hcm", "sac"]) == "ppo-hcm"
    assert default_target(["fast", "no-climb", "no-near"]) == "fast"  # an ablation: its whole preset
    with pytest.raises(ValueError, match="no arms"):
        default_target([])


@pytest.mark.parametrize("arms", [3, 10, 12, 20, 27])
def test_every_arm_gets_its_own_colour(arms: int) -> None:
    from curiofly.report.figures import arm_colours

    colours = arm_colours([f"arm{i}" for i in range(arms)])
    assert len(set(colours.values())) == arms
    if arms <= 10:  # the default cycle, as every earlier report drew them
        assert list(colours.values()) == [f"C{i}" for i in range(arms)]
