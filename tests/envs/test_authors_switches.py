"""The task-side switches that reproduce the authors' code (SPEC §10), each against hand-computed values,
and each one's default against the paper's / the fixed behaviour."""

from __future__ import annotations

import math

import pytest
import torch

from curiofly.dynamics.rotations import rotmat_from_euler
from curiofly.envs.observation import desired_heading, relative_attitude
from curiofly.envs.spawn import place_obstacles
from curiofly.envs.termination import in_goal_region

from .conftest import hover_action, place, place_hovering, quiet_hover, quiet_l2fc

W = 0.01  # reward_obstacle_weight
FAR = [(-5.0, -5.0), (5.0, 5.0), (-5.0, 5.0)]  # obstacles out of the way


def yaw_of(quat: torch.Tensor) -> float:
    w, x, y, z = quat.tolist()
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


# ---------------------------------------------------------------------------------------- action rounding
def test_action_rounding_to_a_hundredth_before_the_command_layer(make) -> None:
    env = make(quiet_l2fc(action_resolution=0.01), n=1)
    obs, *_ = env.step(torch.tensor([[0.123456, -0.4449, 0.7351, 1.3]]))
    u = [(a + 1) / 2 for a in (0.12, -0.44, 0.74, 1.0)]  # rounded, then clipped to [-1, 1]
    assert obs[0, 24:28].tolist() == pytest.approx(u, abs=1e-6)
    default = make(quiet_l2fc(), n=1)
    obs, *_ = default.step(torch.tensor([[0.123456, -0.4449, 0.7351, 1.3]]))
    assert obs[0, 24:28].tolist() == pytest.approx([0.561728, 0.27755, 0.86755, 1.0], abs=1e-6)


# ----------------------------------------------------------------------------------- position truncation
def test_positions_truncated_to_cm_for_reward_and_termination(make) -> None:
    cfg = quiet_l2fc(position_truncation=0.01, grace_steps=0)
    env = make(cfg, n=1)
    place_hovering(env, pos=(1.2378, -2.3456, 1.5), obstacles=FAR)
    _, _, term, _, info = env.step(hover_action(env))
    x, y, z = env.state.vehicle.pos[0].tolist()
    tx, ty, tz = (math.trunc(v * 100) / 100 for v in (x, y, z))
    assert (tx, ty) == (1.23, -2.34)
    r_pos = (10 * (1 - abs(tx) / 10) + 10 * (1 - abs(ty) / 10) + 10 * (1 - abs(tz - 1.5) / 5)) / 3
    assert info["reward_terms"]["r_pos"].item() == pytest.approx(r_pos, abs=1e-5)
    exact = (10 * (1 - abs(x) / 10) + 10 * (1 - abs(y) / 10) + 10 * (1 - abs(z - 1.5) / 5)) / 3
    assert abs(r_pos - exact) > 0.004  # (0.0078 + 0.0056) / 3: the two differ visibly
    assert obs_x_exact(info) == pytest.approx(round(x, 2), abs=1e-6)  # the observation is not truncated

    # Ground rule z <= 0.2 m: at 0.2095 m only the truncated position (0.20) is on the ground.
    for trunc, crashes in ((0.01, True), (0.0, False)):
        env = make(quiet_l2fc(position_truncation=trunc, grace_steps=0), n=1)
        place_hovering(env, pos=(3.0, 3.0, 0.2095), obstacles=FAR)
        _, reward, term, _, info = env.step(hover_action(env))
        assert term.item() == crashes and (int(info["episode"]["crash_reason"]) == 4) == crashes


def obs_x_exact(info) -> float:
    return info["final_obs"][0, 0].item()


# ---------------------------------------------------------------------------------------- obs[37] XY
@pytest.mark.parametrize(("mode", "expected"), [("xy", 5.0), ("3d", math.sqrt(26.0))])
def test_goal_distance_observation_xy_or_3d(make, mode, expected) -> None:
    env = make(quiet_l2fc(goal_distance_obs=mode), n=1)
    place_hovering(env, pos=(3.0, 4.0, 0.5), obstacles=FAR)
    obs, *_ = env.step(hover_action(env))
    assert obs[0, 37].item() == pytest.approx(expected, abs=1e-3)
    start = make(quiet_l2fc(goal_distance_obs=mode), n=3, seed=2)
    obs, _ = start.reset(seed=2)
    pos = start.state.vehicle.pos
    dist = pos[:, :2].norm(dim=-1) if mode == "xy" else (pos - torch.tensor([0, 0, 1.5])).norm(dim=-1)
    assert torch.allclose(obs[:, 37], dist)


# ------------------------------------------------------------------------------------ authors' bearing
def test_authors_bearing_is_right_for_x_below_zero_and_reversed_above() -> None:
    goal = torch.tensor([0.0, 0.0, 1.5])
    pos = torch.tensor([[3.0, 4.0, 1.0], [-3.0, 4.0, 1.0], [0.0, -2.0, 1.0]])
    last = torch.zeros(3, 2)
    authors = desired_heading(pos, goal, last, 0.5, "authors")
    # arctan(dy / dx): (3, 4) -> dy/dx = -4/-3 -> arctan(4/3) = 53.13 deg, pointing away from the goal
    assert authors[0].tolist() == pytest.approx([0.6, 0.8], abs=1e-6)
    assert authors[1].tolist() == pytest.approx([0.6, -0.8], abs=1e-6)  # (-3, 4): the true bearing
    assert authors[2].tolist() == pytest.approx([0.0, 1.0], abs=1e-6)  # dx = 0: arctan(+inf) = 90 deg
    fixed = desired_heading(pos, goal, last, 0.5)
    assert fixed[0].tolist() == pytest.approx([-0.6, -0.8], abs=1e-6)
    assert fixed[1].tolist() == pytest.approx([0.6, -0.8], abs=1e-6)


def test_authors_yaw_error_is_not_wrapped() -> None:
    rot = rotmat_from_euler(torch.zeros(1), torch.zeros(1), torch.tensor([math.radians(170.0)]))
    a = math.radians(-45.0)  # the bearing from (-3, 3) to the origin
    heading = torch.tensor([[math.cos(a), math.sin(a)]])
    rot_w, _, _, wrapped = relative_attitude(rot, heading)
    rot_u, _, _, unwrapped = relative_attitude(rot, heading, wrap=False)
    assert math.degrees(unwrapped.item()) == pytest.approx(215.0, abs=1e-3)
    assert math.degrees(wrapped.item()) == pytest.approx(-145.0, abs=1e-3)
    assert torch.equal(rot_w, rot_u)


def test_authors_yaw_target_in_the_env_rewards_facing_away_for_x_above_zero(make) -> None:
    env = make(quiet_l2fc(yaw_target="authors"), n=1)
    place_hovering(env, pos=(3.0, 4.0, 1.5), obstacles=FAR)  # yaw 0; authors' psi_d = 53.13 deg
    _, _, _, _, info = env.step(hover_action(env))
    assert info["reward_terms"]["r_yaw"].item() == pytest.approx(-math.atan(4 / 3), abs=1e-4)
    default = make(quiet_l2fc(), n=1)
    place_hovering(default, pos=(3.0, 4.0, 1.5), obstacles=FAR)  # psi_d = atan2(-4, -3) = -126.87 deg
    _, _, _, _, info = default.step(hover_action(default))
    assert info["reward_terms"]["r_yaw"].item() == pytest.approx(-abs(math.atan2(-4, -3)), abs=1e-4)


# ------------------------------------------------------------------------------ signed yaw in the region
def test_signed_yaw_error_passes_the_success_region_check() -> None:
    pos = torch.tensor([[0.0, 0.0, 1.5]] * 3)
    err = torch.tensor([-0.5, 0.05, 0.5])
    assert in_goal_region(pos, err, quiet_l2fc(success_yaw_signed=True)).tolist() == [True, True, False]
    assert in_goal_region(pos, err, quiet_l2fc()).tolist() == [False, True, False]


# ------------------------------------------------------------------------------------ first obstacle
def test_skipped_first_obstacle_check_lets_it_spawn_close_to_the_vehicle() -> None:
    spawn = torch.tensor([[5.2, 0.0]]).expand(2000, 2)
    for check in (True, False):
        cfg = quiet_l2fc(obstacle_check_first=check)
        obstacles = place_obstacles(spawn, cfg, torch.Generator().manual_seed(0))
        d = (obstacles - spawn[:, None]).norm(dim=-1)  # (M, 3)
        # on the line, f in {10..44}/50: (1 - f) 5.2 < 1 m for f >= 41/50, i.e. 4 of 35 draws
        close = (d[:, 0] < 1.0).float().mean().item()
        assert (close == 0.0) if check else (close == pytest.approx(4 / 35, abs=0.03))
        assert (d[:, 1:] >= 1.0).all()  # the others are checked either way


# --------------------------------------------------------------------------------- leaky accumulator
def _standing(make, **kw):
    """A vehicle standing on its gear at (3, 4) with idle rotors: its obstacle distances never change."""
    env = make(quiet_l2fc(grace_steps=1000, **kw), n=1)
    place(env, pos=(3.0, 4.0, 0.1), rpy_deg=(0.0, 0.0, 0.0), heading_deg=0.0,
          obstacles=[(0.0, 0.0), (3.0, 0.0), (0.0, 4.0)])  # fmt: skip
    return env, torch.full((1, 4), -1.0)


def test_leaky_obstacle_accumulator_over_three_steps(make) -> None:
    env, idle = _standing(make, obstacle_accumulator="leaky")
    d = 5.0 + 4.0 + 3.0
    # D_t = t d; mean(D_1..D_t) = (t + 1) d / 2; r_obs = w D_t / mean = 2 w t / (t + 1)
    for t, expected in ((1, W), (2, W * 4 / 3), (3, W * 3 / 2)):
        _, _, term, _, info = env.step(idle)
        assert not term.item()
        assert info["reward_terms"]["r_obs"].item() == pytest.approx(expected, rel=1e-5), t
    assert env.state.obstacle_leak[0].tolist() == pytest.approx([3 * d, 6 * d, 3.0], rel=1e-5)
    env.state = env.state._replace(vehicle=env.state.vehicle._replace(pos=torch.tensor([[3.0, 4.0, 6.0]])))
    _, _, term, _, _ = env.step(idle)  # crash: the accumulator is not cleared at the reset
    assert term.item()
    assert env.state.obstacle_leak[0, 2].item() == 4.0 and env.state.obstacle_leak[0, 0].item() > 3 * d

    default, idle = _standing(make)
    for _ in range(3):
        _, _, _, _, info = default.step(idle)
        assert info["reward_terms"]["r_obs"].item() == pytest.approx(W, rel=1e-6)  # D / mean(D) = 1
    assert default.state.obstacle_leak.abs().max().item() == 0.0


# --------------------------------------------------------------------------------- terminal reward
def _start_terms(env) -> tuple[float, float]:
    """r_yaw and the XY obstacle-distance sum D of copy 0's current state (a fresh start after a reset)."""
    s = env.state
    x, y, _ = s.vehicle.pos[0].tolist()
    e = wrap(yaw_of(s.vehicle.quat[0]) - math.atan2(-y, -x))
    d = sum(math.hypot(ox - x, oy - y) for ox, oy in s.obstacles[0].tolist())
    return -abs(e), d


@pytest.mark.parametrize("ending", ["crash", "success"])
def test_authors_terminal_reward_keeps_yaw_velocity_obstacle_terms_at_the_new_start(make, ending) -> None:
    value = {"crash": -10.0, "success": 500.0}[ending]
    for mode in ("authors", "replace"):
        env = make(quiet_l2fc(terminal_reward=mode, hold_steps=1), n=1, seed=4)
        if ending == "crash":
            place(env, pos=(3.0, 4.0, 6.0), heading_deg=0.0, obstacles=FAR)
        else:
            place_hovering(env, obstacles=FAR)
        _, reward, term, _, info = env.step(hover_action(env))
        assert term.item() and bool(info["episode"]["success"]) == (ending == "success")
        r_yaw, d = _start_terms(env)
        assert d > 0 and r_yaw < -1e-3
        # the new start is at rest (r_vel = 0); its episode accumulator holds only D: r_obs = w D / D = w
        expected = value + r_yaw + W if mode == "authors" else value
        assert reward.item() == pytest.approx(expected, abs=1e-4), mode


def test_authors_terminal_reward_with_the_leaky_accumulator_takes_the_starts_distances(make) -> None:
    env, idle = _standing(make, terminal_reward="authors", obstacle_accumulator="leaky")
    d = 12.0
    env.step(idle)
    env.step(idle)  # leak = [2d, 3d, 2]
    env.state = env.state._replace(vehicle=env.state.vehicle._replace(pos=torch.tensor([[3.0, 4.0, 6.0]])))
    _, reward, term, _, _ = env.step(idle)
    assert term.item()
    r_yaw, d_start = _start_terms(env)
    acc = 2 * d + d_start  # the start's D enters the never-cleared accumulator
    mean = (3 * d + acc) / 3
    assert reward.item() == pytest.approx(-10.0 + r_yaw + W * acc / mean, abs=1e-4)
    assert env.state.obstacle_leak[0].tolist() == pytest.approx([acc, 3 * d + acc, 3.0], rel=1e-5)


def test_authors_terminal_reward_on_hover_has_no_obstacle_term(make) -> None:
    env = make(quiet_hover(terminal_reward="authors"), n=1)
    place(env, pos=(0.0, 1.0, 6.0), heading_deg=0.0)
    _, reward, term, _, _ = env.step(hover_action(env))
    assert term.item()
    r_yaw, _ = _start_terms(env)
    assert reward.item() == pytest.approx(-10.0 + r_yaw, abs=1e-4)


# -------------------------------------------------------------------------------- success hold
def test_success_counter_carried_across_episodes(make) -> None:
    env = make(quiet_l2fc(hold_steps=3, hold_across_episodes=True), n=1)
    place_hovering(env, hold=2, obstacles=FAR)
    _, _, term, _, _ = env.step(hover_action(env))
    assert term.item() and int(env.state.hold) == 3  # the new episode starts with the old count
    place_hovering(env, obstacles=FAR)
    _, reward, term, _, info = env.step(hover_action(env))
    assert term.item() and info["episode"]["success"].item() and int(info["episode"]["length"]) == 1
    place_hovering(env, pos=(2.0, 0.0, 1.5), obstacles=FAR)
    env.step(hover_action(env))
    assert int(env.state.hold) == 4  # leaving the region does not restart it either

    default = make(quiet_l2fc(hold_steps=3), n=1)
    place_hovering(default, hold=2, obstacles=FAR)
    _, _, term, _, _ = default.step(hover_action(default))
    assert term.item() and int(default.state.hold) == 0
    with pytest.raises(ValueError, match="hold_across_episodes"):
        quiet_l2fc(hold_consecutive=True, hold_across_episodes=True)


# -------------------------------------------------------------------------------- horizon reset
def test_horizon_reset_starts_every_copy_on_the_ground_with_yaw_zero(make) -> None:
    env = make(quiet_l2fc(hold_across_episodes=True), n=4, seed=1)
    for _ in range(3):
        env.step(torch.zeros(4, 4))
    env.state = env.state._replace(hold=torch.tensor([0, 1, 2, 3]))
    resets = env.state.resets.clone()
    slot = torch.remainder(resets, env.pool_size)
    next_xy = env._pool[torch.arange(4), slot, :2].clone()
    sectors = env.spawn_sector.clone()
    obs = env.horizon_reset()
    s = env.state
    assert torch.equal(s.vehicle.pos[:, :2], next_xy) and (s.vehicle.pos[:, 2] == 0.1).all()
    assert torch.equal(s.vehicle.quat, torch.tensor([[1.0, 0.0, 0.0, 0.0]]).expand(4, 4))
    assert (s.step == 0).all() and torch.equal(s.resets, resets + 1)
    assert torch.equal(env.spawn_sector, torch.remainder(sectors, 12) + 1)
    assert s.hold.tolist() == [0, 1, 2, 3]  # carried, as at every reset with hold_across_episodes
    assert torch.allclose(obs[:, :3], torch.round(s.vehicle.pos * 100) / 100)
    assert obs[:, 3:9].abs().max() == 0
    # the observation's attitude block holds the yaw error -psi_d of a yaw-0 start
    for i in range(4):
        x, y = s.vehicle.pos[i, :2].tolist()
        e = -math.atan2(-y, -x)
        assert obs[i, 9:11].tolist() == pytest.approx([math.cos(e), -math.sin(e)], abs=1e-5)
    _, _, _, _, info = env.step(torch.zeros(4, 4))  # and steps on from there
    assert not info["episode"]["done"].any()
