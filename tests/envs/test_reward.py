"""Reward terms at constructed states equal hand-computed values (SPEC §3)."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from curiofly.config import L2FCConfig
from curiofly.dynamics.rotations import rotmat_from_euler
from curiofly.envs.observation import relative_attitude
from curiofly.envs.reward import REWARD_TERMS, position_score, reward_terms

from .conftest import place, quiet_l2fc

CFG = L2FCConfig()


def terms_at(
    pos=(0.0, 0.0, 1.5),
    rpy_deg=(0.0, 0.0, 0.0),
    vel=(0.0, 0.0, 0.0),
    omega=(0.0, 0.0, 0.0),
    d=3.0,
    d_mean=3.0,
):
    t = lambda v: torch.tensor([v], dtype=torch.float32)  # noqa: E731
    roll, pitch, yaw_err = (t(math.radians(a)) for a in rpy_deg)
    return reward_terms(
        torch.tensor([pos]),
        roll,
        pitch,
        yaw_err,
        torch.tensor([vel]),
        torch.tensor([omega]),
        t(d),
        t(d_mean),
        CFG,
    )


def test_at_the_goal_r_pos_is_10_and_the_penalties_vanish() -> None:
    r = terms_at()
    assert r.r_pos.item() == pytest.approx(10.0)
    assert r.r_att.item() == 0.0 and r.r_yaw.item() == 0.0 and r.r_vel.item() == 0.0


@pytest.mark.parametrize(
    ("pos", "expected"),
    [
        ((4.99, 0.0, 1.5), (10 * (1 - 0.499) + 10 + 10) / 3),  # just inside the x limit of 5 m
        ((5.01, 0.0, 1.5), (-1 + 10 + 10) / 3),  # just outside: the axis scores -1
        ((0.0, -4.99, 1.5), (10 + 10 * (1 - 0.499) + 10) / 3),
        ((0.0, -5.01, 1.5), (10 - 1 + 10) / 3),
        ((0.0, 0.0, 1.5 + 1.99), (10 + 10 + 10 * (1 - 1.99 / 5)) / 3),  # z limit is 2 m, norm 5 m
        ((0.0, 0.0, 1.5 + 2.01), (10 + 10 - 1) / 3),
        ((0.0, 0.0, 1.5 - 2.01), (10 + 10 - 1) / 3),
        ((6.0, 6.0, 4.0), (-1 - 1 - 1) / 3),
        ((2.0, -3.0, 0.5), (8 + 7 + 8) / 3),
    ],
)
def test_position_reward_per_axis_thresholds(pos, expected) -> None:
    assert terms_at(pos=pos).r_pos.item() == pytest.approx(expected, abs=1e-4)


def test_position_score_at_exactly_the_limit_is_still_linear() -> None:
    assert position_score(torch.tensor([5.0]), 10.0, 10.0, 5.0, -1.0).item() == pytest.approx(5.0)


def test_attitude_reward_is_in_degrees_over_25() -> None:
    r = terms_at(rpy_deg=(10.0, -5.0, 20.0))
    assert r.r_att.item() == pytest.approx(-(10 + 5 + 20) / 25, abs=1e-5)


def test_yaw_reward_is_minus_abs_error_in_radians() -> None:
    assert terms_at(rpy_deg=(0.0, 0.0, 30.0)).r_yaw.item() == pytest.approx(-math.radians(30), abs=1e-6)
    assert terms_at(rpy_deg=(0.0, 0.0, -30.0)).r_yaw.item() == pytest.approx(-math.radians(30), abs=1e-6)


@pytest.mark.parametrize(
    ("yaw_deg", "target_deg", "error_deg"),
    [
        (170.0, -170.0, -20.0),
        (-170.0, 170.0, 20.0),
        (10.0, -10.0, 20.0),
        (0.0, 180.0, 180.0),
        (90.0, -89.0, 179.0),
        (-90.0, 91.0, 179.0),
    ],
)
def test_yaw_error_wraps_into_minus_pi_pi(yaw_deg, target_deg, error_deg) -> None:
    rot = rotmat_from_euler(torch.zeros(1), torch.zeros(1), torch.tensor([math.radians(yaw_deg)]))
    a = math.radians(target_deg)
    heading = torch.tensor([[math.cos(a), math.sin(a)]])
    _, roll, pitch, err = relative_attitude(rot, heading)
    assert math.degrees(err.item()) == pytest.approx(error_deg, abs=1e-3)
    assert roll.item() == pytest.approx(0.0, abs=1e-6) and pitch.item() == pytest.approx(0.0, abs=1e-6)
    r_yaw = reward_terms(
        torch.tensor([[0.0, 0.0, 1.5]]), roll, pitch, err, torch.zeros(1, 3), torch.zeros(1, 3),
        torch.ones(1), torch.ones(1), CFG,
    ).r_yaw  # fmt: skip
    assert r_yaw.item() == pytest.approx(-math.radians(abs(error_deg)), abs=1e-5)


def test_velocity_reward_rewards_motion_as_the_authors_code() -> None:
    r = terms_at(vel=(3.0, 4.0, 0.0), omega=(0.0, 0.0, 2.0))
    assert r.r_vel.item() == pytest.approx(0.3 * 5.0 + 0.06 * 2.0)


def test_obstacle_reward_is_weight_times_d_over_its_running_mean() -> None:
    assert terms_at(d=6.0, d_mean=3.0).r_obs.item() == pytest.approx(0.02)
    assert terms_at(d=3.0, d_mean=6.0).r_obs.item() == pytest.approx(0.005)


def test_env_reports_each_term_and_their_sum_at_a_constructed_state(make) -> None:
    env = make(quiet_l2fc())
    # Level hover at the goal, facing +x with target +x; obstacles at 2, 3, 4 m: D = 9 on the first step.
    hover = env.vehicle.hover_rotor_speed
    u = hover / 1000.0
    place(env, pos=(0.0, 0.0, 1.5), rpy_deg=(0, 0, 0), rotor_speed=hover, filtered=math.sqrt(u),
          heading_deg=0.0, obstacles=[(2.0, 0.0), (0.0, 3.0), (-4.0, 0.0)], step=0)  # fmt: skip
    obs, reward, term, trunc, info = env.step(torch.full((1, 4), 2 * u - 1))
    terms = info["reward_terms"]
    assert set(terms) == set(REWARD_TERMS)
    assert terms["r_prog"].item() == 0.0 and terms["r_near"].item() == 0.0  # the shaping is off by default
    assert terms["r_pos"].item() == pytest.approx(10.0, abs=1e-3)
    assert terms["r_att"].item() == pytest.approx(0.0, abs=1e-3)
    assert terms["r_yaw"].item() == pytest.approx(0.0, abs=1e-4)
    assert terms["r_vel"].item() == pytest.approx(0.0, abs=1e-3)
    assert terms["r_obs"].item() == pytest.approx(0.01, abs=1e-6)  # first step: D equals its mean
    assert reward.item() == pytest.approx(sum(t.item() for t in terms.values()), abs=1e-5)
    # Second step: still D = 9 and mean 9.
    _, reward2, _, _, info2 = env.step(torch.full((1, 4), 2 * u - 1))
    assert info2["reward_terms"]["r_obs"].item() == pytest.approx(0.01, abs=1e-5)


def test_env_shaping_terms_use_the_world_velocity_and_the_obstacle_clearance(make) -> None:
    env = make(quiet_l2fc(reward_progress_xy_weight=1.0, reward_near_weight=2.0, reward_near_margin=1.0))
    # 4 m out on +x flying at 1 m/s towards the goal; one obstacle 0.5 m beyond the hit distance (0.65 m).
    hover = env.vehicle.hover_rotor_speed
    u = hover / 1000.0
    place(env, pos=(4.0, 0.0, 1.5), vel=(-1.0, 0.0, 0.0), rotor_speed=hover, filtered=math.sqrt(u),
          heading_deg=180.0, obstacles=[(4.0, 1.15), (-5.0, 5.0), (-6.0, -6.0)], step=0)  # fmt: skip
    _, reward, _, _, info = env.step(torch.full((1, 4), 2 * u - 1))
    terms = info["reward_terms"]
    assert terms["r_prog"].item() == pytest.approx(1.0, abs=2e-2)  # 1 m/s towards the goal
    assert terms["r_near"].item() == pytest.approx(-2.0 * 0.5, abs=2e-2)  # half-way into the margin
    assert reward.item() == pytest.approx(sum(t.item() for t in terms.values()), abs=1e-4)


def test_terminal_reward_replaces_all_terms(make) -> None:
    env = make(quiet_l2fc())
    place(env, pos=(0.0, 0.0, 5.5), heading_deg=0.0)  # above the 5 m ceiling: crash
    _, reward, term, _, info = env.step(torch.zeros(1, 4))
    assert term.item() and reward.item() == -10.0
    assert info["reward_terms"]["r_pos"].item() != 0.0  # the terms are still reported


def test_progress_term_is_the_weighted_speed_towards_the_goal_horizontally_and_vertically() -> None:
    cfg = L2FCConfig(reward_progress_xy_weight=2.0, reward_progress_z_weight=5.0)
    pos = torch.tensor([[3.0, 4.0, 1.5], [3.0, 4.0, 1.5], [0.0, 0.0, 0.1], [1.0, 0.0, 2.5]])
    vel = torch.tensor(
        [[-0.6, -0.8, 0.0], [0.8, -0.6, 0.0], [0.0, 0.0, 0.5], [-1.0, 0.0, 0.5]]
    )  # towards, across, climbing from the ground, towards in xy but climbing above the goal
    z4 = torch.zeros(4)
    r = reward_terms(pos, z4, z4, z4, vel, torch.zeros(4, 3), z4 + 3, z4 + 3, cfg)
    assert r.r_prog.tolist() == pytest.approx([2.0, 0.0, 2.5, 2.0 - 2.5], abs=1e-6)
    assert terms_at(vel=(1.0, 0.0, 1.0)).r_prog.item() == 0.0  # off by default


def test_across_speed_term_costs_the_horizontal_speed_across_the_line_to_the_goal() -> None:
    cfg = L2FCConfig(reward_progress_xy_weight=2.0, reward_across_speed_weight=0.5)
    pos = torch.tensor([[3.0, 4.0, 1.5], [3.0, 4.0, 1.5], [3.0, 4.0, 1.5], [0.0, 4.0, 1.5]])
    vel = torch.tensor(
        [[-0.6, -0.8, 0.0], [0.8, -0.6, 0.0], [0.0, 0.0, 3.0], [1.0, -1.0, 0.0]]
    )  # towards the goal, across it, vertical only, 1 m/s towards and 1 m/s across
    z4 = torch.zeros(4)
    r = reward_terms(pos, z4, z4, z4, vel, torch.zeros(4, 3), z4 + 3, z4 + 3, cfg)
    assert r.r_prog.tolist() == pytest.approx([2.0, -0.5, 0.0, 2.0 - 0.5], abs=1e-6)
    alone = reward_terms(pos, z4, z4, z4, vel, torch.zeros(4, 3), z4 + 3, z4 + 3,
                         L2FCConfig(reward_across_speed_weight=0.5))  # fmt: skip
    assert alone.r_prog.tolist() == pytest.approx([0.0, -0.5, 0.0, -0.5], abs=1e-6)  # on without progress


def test_yaw_radius_fades_the_yaw_costs_from_r_to_2r_away_from_the_goal() -> None:
    cfg = L2FCConfig(reward_yaw_radius=2.0)
    pos = torch.tensor(
        [[1.2, 1.6, 1.5], [3.0, 0.0, 1.5], [0.0, -4.0, 1.5], [6.0, 0.0, 1.5]]
    )  # d = 2, 3, 4, 6
    roll, yaw_err = torch.full((4,), math.radians(10.0)), torch.full((4,), math.radians(50.0))
    z4, z43 = torch.zeros(4), torch.zeros(4, 3)
    r = reward_terms(pos, roll, z4, yaw_err, z43, z43, z4 + 3, z4 + 3, cfg)
    gate = torch.tensor([1.0, 0.5, 0.0, 0.0])  # full within R, half way at 1.5 R, none from 2 R
    assert r.r_yaw.tolist() == pytest.approx((-math.radians(50.0) * gate).tolist(), abs=1e-6)
    assert r.r_att.tolist() == pytest.approx((-(10.0 + 50.0 * gate) / 25.0).tolist(), abs=1e-5)  # roll stays
    paper = reward_terms(pos, roll, z4, yaw_err, z43, z43, z4 + 3, z4 + 3, CFG)
    assert paper.r_yaw.tolist() == pytest.approx([-math.radians(50.0)] * 4)  # off by default: everywhere


def test_takeoff_term_pays_the_mean_command_only_at_or_below_the_ground_altitude() -> None:
    cfg = L2FCConfig(reward_takeoff_weight=4.0)
    pos = torch.tensor([[0.0, 0.0, 0.1], [0.0, 0.0, 0.2], [0.0, 0.0, 0.25], [0.0, 0.0, 0.1]])
    command = torch.tensor([[1.0, 1.0, 1.0, 1.0], [0.9, 0.5, 0.7, 0.3], [1.0, 1.0, 1.0, 1.0], [0.0] * 4])
    z4, z43 = torch.zeros(4), torch.zeros(4, 3)
    r = reward_terms(pos, z4, z4, z4, z43, z43, z4 + 3, z4 + 3, cfg, command=command)
    assert r.r_prog.tolist() == pytest.approx([4.0, 4.0 * 0.6, 0.0, 0.0], abs=1e-6)
    off = reward_terms(pos, z4, z4, z4, z43, z43, z4 + 3, z4 + 3, CFG, command=command)
    assert off.r_prog.tolist() == [0.0] * 4  # off by default


def test_takeoff_term_of_the_min_form_pays_the_lowest_motor_command() -> None:
    cfg = L2FCConfig(reward_takeoff_weight=4.0, reward_takeoff_form="min")
    pos = torch.tensor([[0.0, 0.0, 0.1], [0.0, 0.0, 0.2], [0.0, 0.0, 0.1], [0.0, 0.0, 0.25]])
    # full throttle; two motors of an opposite pair low (a yaw torque); all equal; in the air
    command = torch.tensor([[1.0] * 4, [0.2, 1.0, 0.3, 1.0], [0.7] * 4, [0.2, 1.0, 0.3, 1.0]])
    z4, z43 = torch.zeros(4), torch.zeros(4, 3)
    r = reward_terms(pos, z4, z4, z4, z43, z43, z4 + 3, z4 + 3, cfg, command=command)
    assert r.r_prog.tolist() == pytest.approx([4.0, 4.0 * 0.2, 4.0 * 0.7, 0.0], abs=1e-6)
    by_mean = dataclasses.replace(cfg, reward_takeoff_form="mean")
    mean = reward_terms(pos, z4, z4, z4, z43, z43, z4 + 3, z4 + 3, by_mean, command=command)
    assert mean.r_prog.tolist() == pytest.approx([4.0, 4.0 * 0.625, 4.0 * 0.7, 0.0], abs=1e-6)


def test_overspeed_term_costs_horizontal_speed_above_the_limit_in_any_direction() -> None:
    cfg = L2FCConfig(reward_overspeed_weight=2.0, reward_speed_limit=1.5)
    pos = torch.tensor([[4.0, 0.0, 1.5]] * 4)  # the goal lies towards -x
    # 3 m/s away from the goal; 2 m/s sideways while climbing at 1.5 (|v| = 2.5, |v_xy| = 2); at the
    # limit; climbing only.
    vel = torch.tensor([[3.0, 0.0, 0.0], [0.0, 2.0, 1.5], [0.0, -1.5, 0.0], [0.0, 0.0, 4.0]])
    z4 = torch.zeros(4)
    r = reward_terms(pos, z4, z4, z4, vel, torch.zeros(4, 3), z4 + 3, z4 + 3, cfg)
    assert r.r_prog.tolist() == pytest.approx([-2.0 * 1.5, -2.0 * 0.5, 0.0, 0.0], abs=1e-6)
    off = reward_terms(pos, z4, z4, z4, vel, torch.zeros(4, 3), z4 + 3, z4 + 3, CFG)
    assert off.r_prog.tolist() == [0.0] * 4  # off by default


def test_env_takeoff_term_sees_the_steps_command(make) -> None:
    env = make(quiet_l2fc(reward_takeoff_weight=2.0))
    place(env, pos=(4.0, 0.0, 0.1), heading_deg=180.0, step=0)  # a ground spawn, at rest
    _, _, _, _, info = env.step(torch.full((1, 4), 0.6))  # u = 0.8 on every motor
    assert info["reward_terms"]["r_prog"].item() == pytest.approx(2.0 * 0.8, abs=1e-5)
    place(env, pos=(4.0, 0.0, 1.5), heading_deg=180.0, step=0)  # in the air: no take-off pay
    _, _, _, _, info = env.step(torch.full((1, 4), 0.6))
    assert info["reward_terms"]["r_prog"].item() == pytest.approx(0.0, abs=1e-6)


def test_near_term_grows_linearly_inside_the_margin_and_sums_over_obstacles() -> None:
    cfg = L2FCConfig(reward_near_weight=3.0, reward_near_margin=1.0)
    hit = 0.65
    dist = torch.tensor([[hit + 0.25, hit + 2.0, hit + 1.0], [hit + 0.5, hit + 0.5, 10.0]])
    z2 = torch.zeros(2)
    r = reward_terms(
        torch.zeros(2, 3), z2, z2, z2, torch.zeros(2, 3), torch.zeros(2, 3), z2 + 3, z2 + 3, cfg, dist, hit
    )
    assert r.r_near.tolist() == pytest.approx([-3.0 * 0.75, -3.0 * (0.5 + 0.5)], abs=1e-6)
    assert r.total().tolist() == pytest.approx(
        [sum(getattr(r, k)[i].item() for k in r._fields) for i in range(2)], abs=1e-5
    )


def test_near_goal_radius_fades_the_obstacle_parts_towards_the_goal_not_the_walls() -> None:
    # An obstacle 1.27 m from the goal (SPEC allows 1 m): clearance 0.62 m at the goal itself, so without
    # the fade holding there costs 2 (1 - 0.62) per step. Rows: at the goal, 0.75 m out, 3 m out, and
    # 9.5 m out beside the +x wall (no obstacle near), where the wall part is not faded.
    hit, c = 0.65, 1.27 - 0.65
    pos = torch.tensor([[0.0, 0.0, 1.5], [0.75, 0.0, 1.5], [3.0, 0.0, 1.5], [9.5, 0.0, 1.5]])
    dist = torch.tensor([[1.27, 9.0, 9.0]] * 3 + [[9.0, 9.0, 9.0]])
    z4 = torch.zeros(4)
    args = (pos, z4, z4, z4, torch.zeros(4, 3), torch.zeros(4, 3), z4 + 3, z4 + 3)
    base = {
        "reward_near_weight": 2.0,
        "reward_near_margin": 1.0,
        "reward_wall_weight": 1.0,
        "reward_wall_margin": 2.0,
    }
    plain = reward_terms(*args, L2FCConfig(**base), dist, hit).r_near
    faded = reward_terms(*args, L2FCConfig(**base, reward_near_goal_radius=1.5), dist, hit).r_near
    near = -2.0 * (1.0 - c)
    assert plain.tolist() == pytest.approx([near, near, near, -0.75], abs=1e-6)
    assert faded.tolist() == pytest.approx([0.0, near * 0.75 / 1.5, near, -0.75], abs=1e-6)
    with pytest.raises(ValueError, match="reward_near_goal_radius"):
        L2FCConfig(reward_near_goal_radius=0.0)


def test_wall_term_grows_linearly_inside_the_margin_on_each_axis_and_adds_to_r_near() -> None:
    cfg = L2FCConfig(reward_wall_weight=2.0, reward_wall_margin=2.0, reward_near_weight=3.0)
    # 0.5 m from the +x wall; 1.5 m from -x and 1 m from +y (a corner: both axes); mid-arena; at a wall.
    pos = torch.tensor([[9.5, -3.0, 1.5], [-8.5, 9.0, 1.5], [0.0, 0.0, 1.5], [10.0, 0.0, 1.5]])
    z4 = torch.zeros(4)
    dist = torch.tensor([[0.65 + 0.5, 9.0, 9.0]] + [[9.0, 9.0, 9.0]] * 3)  # row 0 also near an obstacle
    r = reward_terms(pos, z4, z4, z4, torch.zeros(4, 3), torch.zeros(4, 3), z4 + 3, z4 + 3, cfg, dist, 0.65)
    expected = [-2.0 * 0.75 - 3.0 * 0.5, -2.0 * (0.25 + 0.5), 0.0, -2.0 * 1.0]
    assert r.r_near.tolist() == pytest.approx(expected, abs=1e-6)
    default = reward_terms(pos, z4, z4, z4, torch.zeros(4, 3), torch.zeros(4, 3), z4 + 3, z4 + 3, CFG)
    assert default.r_near.tolist() == [0.0] * 4  # off by default


def test_course_closeness_costs_a_course_that_hits_soon_not_one_that_passes_or_recedes() -> None:
    from curiofly.envs.reward import course_closeness

    hit, margin, horizon = 0.65, 1.0, 1.5
    # Obstacle 2 m ahead on +x. Flying at 2 m/s straight at it: closest approach (a hit) in 1 s.
    # At 2 m/s with the obstacle 0.9 m to the side of the course: clearance 0.25 m at t = 1 s.
    # Flying away at 2 m/s, or at 1 m/s straight at it (t = 2 s, beyond the horizon): no cost.
    offset = torch.tensor([[[2.0, 0.0]], [[2.0, 0.9]], [[2.0, 0.0]], [[2.0, 0.0]], [[2.0, 0.0]]])
    vel = torch.tensor([[[2.0, 0.0]], [[2.0, 0.0]], [[-2.0, 0.0]], [[1.0, 0.0]], [[0.0, 0.0]]])
    c = course_closeness(offset, vel, hit, margin, horizon)[:, 0]
    soon = 1.0 - 1.0 / horizon
    assert c.tolist() == pytest.approx([soon, (1.0 - 0.25) * soon, 0.0, 0.0, 0.0], abs=1e-6)


def test_env_course_term_sees_the_obstacles_and_the_velocity(make) -> None:
    env = make(quiet_l2fc(reward_course_weight=4.0, reward_near_margin=1.0, reward_course_horizon=1.5))
    hover = env.vehicle.hover_rotor_speed
    u = hover / 1000.0
    # 4 m out on +x; obstacle 0 1 m towards the goal, the others far. Flying at 1 m/s towards the goal
    # the closest approach (a hit) comes in ~1 s, so the course part is -4 (1 - 1 / 1.5); flying away
    # from it, it is free.
    for vel, expected in (((-1.0, 0.0, 0.0), -4.0 * (1.0 - 1.0 / 1.5)), ((1.0, 0.0, 0.0), 0.0)):
        place(env, pos=(4.0, 0.0, 1.5), vel=vel, rotor_speed=hover, filtered=math.sqrt(u),
              heading_deg=180.0, obstacles=[(3.0, 0.0), (-5.0, 5.0), (-6.0, -6.0)], step=0)  # fmt: skip
        _, _, _, _, info = env.step(torch.full((1, 4), 2 * u - 1))
        assert info["reward_terms"]["r_near"].item() == pytest.approx(expected, abs=5e-2)
