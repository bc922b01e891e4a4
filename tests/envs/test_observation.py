"""The 38-entry observation matches SPEC §3 entry by entry (re-derived with the dynamics' own helpers)."""

from __future__ import annotations

import math

import pytest
import torch

from curiofly.dynamics.rotations import euler_from_quat, quat_to_rotmat, rotmat_from_euler, wrap_angle
from curiofly.envs import OBS_DIM, OBS_INDEX, OBS_NAMES

from .conftest import place, quiet_l2fc


def expected_observation(state, prev_vel_body, prev_omega, goal=(0.0, 0.0, 1.5)):
    """SPEC §3's table, written out from the state (one copy)."""
    v = state.vehicle
    pos = v.pos[0].double()
    rot = quat_to_rotmat(v.quat[:1].double())[0]
    vel_body = rot.T @ v.vel[0].double()
    roll, pitch, yaw = (a.double() for a in euler_from_quat(v.quat[:1]))
    x, y = pos[0].item(), pos[1].item()
    psi_d = math.atan2(goal[1] - y, goal[0] - x)
    e = wrap_angle(yaw - psi_d)
    r_obs = rotmat_from_euler(roll, pitch, e)[0].reshape(9)
    out = {"x": round(x, 2), "y": round(y, 2), "z": round(pos[2].item(), 2)}
    for i, c in enumerate("xyz"):
        out[f"v{c}_body"] = vel_body[i].item()
        out[f"dv{c}_body"] = (vel_body[i] - prev_vel_body[i]).item()
        out[f"w{c}"] = v.omega[0, i].item()
        out[f"dw{c}"] = (v.omega[0, i] - prev_omega[i]).item()
    for r in range(3):
        for c in range(3):
            out[f"rot_{r}{c}"] = r_obs[3 * r + c].item()
    for k in range(4):
        out[f"u{k}"] = state.motor.command[0, k].item()
    for j in range(3):
        ox, oy = state.obstacles[0, j].tolist()
        out[f"obstacle{j}_dx"] = ox - x
        out[f"obstacle{j}_dy"] = oy - y
        out[f"obstacle{j}_dist"] = math.hypot(ox - x, oy - y)
    out["goal_distance"] = math.dist(pos.tolist(), goal)
    return out


def test_index_map_covers_38_entries_in_spec_order() -> None:
    assert OBS_DIM == 38 and len(OBS_NAMES) == 38 and len(set(OBS_NAMES)) == 38
    spans = [(s.start, s.stop) for s in OBS_INDEX.values()]
    assert spans == [(0, 3), (3, 6), (6, 9), (9, 18), (18, 21), (21, 24), (24, 28), (28, 37), (37, 38)]
    assert OBS_NAMES[:3] == ("x", "y", "z") and OBS_NAMES[9] == "rot_00" and OBS_NAMES[17] == "rot_22"
    assert OBS_NAMES[24:28] == ("u0", "u1", "u2", "u3") and OBS_NAMES[37] == "goal_distance"
    assert OBS_NAMES[28:31] == ("obstacle0_dx", "obstacle0_dy", "obstacle0_dist")


def test_reset_observation_entry_by_entry(make) -> None:
    env = make(quiet_l2fc(), seed=4)
    obs, _ = env.reset(seed=4)
    expected = expected_observation(env.state, torch.zeros(3), torch.zeros(3))
    for i, name in enumerate(OBS_NAMES):
        assert obs[0, i].item() == pytest.approx(expected[name], abs=2e-5), name


def test_step_observation_entry_by_entry(make) -> None:
    env = make(quiet_l2fc())
    obstacles = [(2.0, 1.0), (-1.5, 3.0), (4.0, -2.5)]
    flight = dict(vel=(1.0, -0.5, 0.3), omega=(0.4, -0.2, 0.8), rotor_speed=460.0, filtered=0.6)
    place(
        env, pos=(-3.0, 2.0, 2.0), rpy_deg=(12.0, -7.0, 130.0), heading_deg=0.0, obstacles=obstacles, step=30
    )
    place(env, **flight)
    before = env.state
    prev_vel_body = quat_to_rotmat(before.vehicle.quat[:1].double())[0].T @ before.vehicle.vel[0].double()
    env.state = env.state._replace(vel_body=prev_vel_body.float()[None])
    action = torch.tensor([[0.2, -0.4, 0.6, 1.0]])
    obs, _, term, _, info = env.step(action)
    assert not term.item()
    expected = expected_observation(env.state, prev_vel_body, before.vehicle.omega[0].double())
    for i, name in enumerate(OBS_NAMES):
        assert obs[0, i].item() == pytest.approx(expected[name], abs=1e-4), name
    # The previous command is u = (a + 1) / 2 of the action just applied.
    assert obs[0, 24:28].tolist() == pytest.approx([0.6, 0.3, 0.8, 1.0], abs=1e-6)
    assert torch.equal(info["final_obs"], obs)  # not done: final_obs is the observation


def test_position_is_rounded_to_a_centimetre(make) -> None:
    env = make(quiet_l2fc())
    place(env, pos=(1.23456, -2.34567, 2.0), heading_deg=0.0)
    obs, *_ = env.step(torch.zeros(1, 4))
    x, y, z = env.state.vehicle.pos[0].tolist()
    assert obs[0, :3].tolist() == pytest.approx([round(x, 2), round(y, 2), round(z, 2)], abs=1e-6)
    assert abs(obs[0, 0].item() - x) > 1e-3  # really rounded


def test_yaw_target_is_kept_near_the_goal(make) -> None:
    env = make(quiet_l2fc())
    # Within 0.5 m of the goal in x and y the target keeps its last value (here 90 deg).
    place(env, pos=(0.3, -0.2, 1.5), rpy_deg=(0.0, 0.0, 60.0), heading_deg=90.0)
    obs, *_ = env.step(torch.zeros(1, 4))
    yaw_err = math.atan2(obs[0, 12].item(), obs[0, 9].item())  # r10, r00 of the matrix of (0, 0, e)
    assert math.degrees(yaw_err) == pytest.approx(-30.0, abs=0.05)
    # Outside it the bearing to the goal is used: from (3, 3) it is -135 deg.
    place(env, pos=(3.0, 3.0, 1.5), rpy_deg=(0.0, 0.0, 60.0), heading_deg=90.0)
    obs, *_ = env.step(torch.zeros(1, 4))
    yaw_err = math.atan2(obs[0, 12].item(), obs[0, 9].item())
    assert math.degrees(yaw_err) == pytest.approx(wrap_deg(60.0 + 135.0), abs=0.05)


def wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def test_hover_observation_has_zero_obstacle_slots(make) -> None:
    from .conftest import quiet_hover

    env = make(quiet_hover(), n=3)
    obs, *_ = env.step(torch.zeros(3, 4))
    assert (obs[:, 28:37] == 0).all()
    assert torch.isfinite(obs).all()
