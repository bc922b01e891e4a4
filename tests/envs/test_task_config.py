"""L2FCConfig / HoverConfig: SPEC §3 defaults and validation that names the field."""

from __future__ import annotations

import math

import pytest

from curiofly.config import HoverConfig, L2FCConfig


def test_defaults_are_spec_values() -> None:
    cfg = L2FCConfig()
    assert cfg.goal == (0.0, 0.0, 1.5)
    assert (cfg.spawn_inner_half_width, cfg.spawn_outer_half_width) == (5.0, 10.0)
    assert cfg.ground_spawn_probability == 0.5 and cfg.ground_spawn_z == 0.1
    assert cfg.spawn_z_range == (0.1, 3.0)
    assert cfg.spawn_yaw_half_range == math.pi and cfg.spawn_tilt_deg == 0.0
    assert cfg.num_obstacles == 3 and cfg.obstacle_radius == 0.25
    assert cfg.obstacle_fraction_numerators == (10, 44) and cfg.obstacle_fraction_denominator == 50
    assert cfg.obstacle_offset_half_width == 2.0
    assert (cfg.obstacle_min_separation, cfg.obstacle_min_dist_spawn, cfg.obstacle_min_dist_goal) == (
        0.75,
        1.0,
        1.0,
    )
    assert cfg.crash_reward == -10.0 and cfg.success_reward == 500.0
    assert (cfg.max_altitude, cfg.arena_half_width, cfg.max_tilt_deg) == (5.0, 10.0, 80.0)
    assert (cfg.tilt_check_altitude, cfg.ground_altitude, cfg.grace_steps) == (0.4, 0.2, 20)
    assert (cfg.success_half_width_xy, cfg.success_half_height, cfg.success_max_yaw_error) == (0.5, 0.25, 0.1)
    assert cfg.hold_steps == 200 and cfg.hold_consecutive is False
    assert cfg.time_limit == 3000 and cfg.action_repeat == 1
    assert cfg.reward_lin_vel_weight == 0.3 and cfg.reward_ang_vel_weight == 0.06
    assert cfg.reward_obstacle_weight == 0.01 and cfg.reward_att_deg_divisor == 25.0
    assert cfg.visitation_cells == 200
    assert HoverConfig().num_obstacles == 0 and HoverConfig().spawn_radius == 2.0


@pytest.mark.parametrize(
    ("cls", "field", "value"),
    [
        (L2FCConfig, "obstacle_radius", -0.25),
        (L2FCConfig, "hold_steps", 0),
        (L2FCConfig, "hold_steps", 2.5),
        (L2FCConfig, "time_limit", 0),
        (L2FCConfig, "action_repeat", 0),
        (L2FCConfig, "grace_steps", -1),
        (L2FCConfig, "ground_spawn_probability", 1.5),
        (L2FCConfig, "obstacles", 4),
        (L2FCConfig, "spawn_outer_half_width", 4.0),
        (L2FCConfig, "spawn_z_range", (2.0, 1.0)),
        (L2FCConfig, "obstacle_min_separation", -1.0),
        (L2FCConfig, "max_tilt_deg", float("nan")),
        (L2FCConfig, "goal", (0.0, 0.0)),
        (L2FCConfig, "success_half_width_xy", 0.0),
        (L2FCConfig, "obstacle_fraction_numerators", (30, 20)),
        (HoverConfig, "spawn_radius", -2.0),
        (HoverConfig, "hold_steps", 0),
    ],
)
def test_invalid_value_names_the_field(cls: type, field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        cls(**{field: value})
