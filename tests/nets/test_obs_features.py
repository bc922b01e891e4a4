"""The networks' input features (`curiofly.nets.obs_features`). Goal-frame features: checked against the
env's true state, invariant under a rotation of the whole scene about the goal, continuous at the goal,
and wired into training. Obstacles nearest first: a stable sort of the slots, and an input that no longer
depends on the order the task lists its obstacles in. Collision-course features: the closest approach
of a straight flight, against a brute-force search from the env's true state. Range features: rays
marched in the world against the obstacles' circles, blind to the obstacles' order, invariant under a
rotation about the goal, fading to zero at it."""

from __future__ import annotations

import math

import pytest
import torch

from curiofly.envs import OBS_DIM, make_env
from curiofly.nets.config import NetConfig
from curiofly.nets.obs_features import (
    COLLISION_DIM,
    COLLISION_HORIZON,
    GOAL_FRAME_DIM,
    GOAL_FRAME_MIN_RADIUS,
    RANGE_FADE_RADIUS,
    RANGE_HIT_RADIUS,
    RANGE_MAX,
    ObservationFeatures,
    collision_features,
    goal_frame_features,
    obstacles_nearest_first,
    range_features,
)


def _flown_l2fc(steps: int = 40, n: int = 64, seed: int = 3):
    """(obs, state) of an L2FC env after ``steps`` random-action steps: every copy moving and tilted."""
    env = make_env("l2fc", num_envs=n, compile=False)
    obs, _ = env.reset(seed=seed)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        obs, *_ = env.step(torch.rand((n, 4), generator=gen) * 2 - 1)
    return obs.double(), env.state


def test_features_match_the_true_geometry() -> None:
    """From the env's own state (world position, world velocity, obstacle centres), not from the
    observation: the obstacle offsets and the velocity rotated into the frame whose x axis points from
    the vehicle to the goal."""
    obs, state = _flown_l2fc()
    feats = goal_frame_features(obs)
    pos = state.vehicle.pos.double()[:, :2]
    vel_world = state.vehicle.vel.double()
    shown = obs[:, :2]  # rounded to 0.01 m: the features' frame comes from what the observation shows
    far = shown.norm(dim=-1) > GOAL_FRAME_MIN_RADIUS
    assert far.sum() > 50
    psi = torch.atan2(-shown[:, 1], -shown[:, 0])  # heading to the goal
    c, s = torch.cos(psi), torch.sin(psi)
    for j in range(3):
        d = state.obstacles[:, j].double() - pos  # (N, 2) world offset of the centre (exact position)
        along = d[:, 0] * c + d[:, 1] * s
        across = -d[:, 0] * s + d[:, 1] * c
        torch.testing.assert_close(feats[far, 2 * j], along[far], atol=1e-5, rtol=0)
        torch.testing.assert_close(feats[far, 2 * j + 1], across[far], atol=1e-5, rtol=0)
    vx, vy, vz = vel_world.unbind(-1)
    v_goal = torch.stack((vx * c + vy * s, -vx * s + vy * c, vz), dim=-1)
    # The observation's heading is the true bearing from the exact position (the features' from the
    # rounded one): they agree to the rounding's angle, ~0.01 m / 5 m.
    torch.testing.assert_close(feats[far, 6:9], v_goal[far], atol=5e-3 * (1 + v_goal.abs().max()), rtol=0)
    assert v_goal[far].abs().max() > 0.1  # the check has something to compare


def test_the_velocity_block_is_the_body_velocity_in_the_goal_frame() -> None:
    obs = torch.zeros(OBS_DIM)
    obs[0] = 5.0  # the goal lies along -x
    yaw_error = math.radians(90.0)  # the nose points 90 degrees left of the goal
    rot = torch.tensor(
        [[math.cos(yaw_error), -math.sin(yaw_error), 0.0], [math.sin(yaw_error), math.cos(yaw_error), 0.0],
         [0.0, 0.0, 1.0]]
    )  # fmt: skip
    obs[9:18] = rot.flatten()
    obs[3:6] = torch.tensor([1.0, 0.0, 0.5])  # forwards and up, in the body frame
    torch.testing.assert_close(goal_frame_features(obs)[6:], torch.tensor([0.0, 1.0, 0.5]), atol=1e-6, rtol=0)


def test_invariant_under_a_rotation_of_the_scene_about_the_goal() -> None:
    obs, _ = _flown_l2fc(steps=20, n=16)
    a = 0.7
    rz = torch.tensor([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]], dtype=obs.dtype)
    turned = obs.clone()
    turned[:, 0:2] = obs[:, 0:2] @ rz.T  # world position; attitude and body velocity are goal-relative
    for j in range(3):
        turned[:, 28 + 3 * j : 30 + 3 * j] = obs[:, 28 + 3 * j : 30 + 3 * j] @ rz.T
    torch.testing.assert_close(goal_frame_features(turned), goal_frame_features(obs), atol=1e-9, rtol=0)


def test_continuous_at_the_goal() -> None:
    """Inside the minimum radius the axes shrink to zero instead of swinging round."""
    obs = torch.zeros(3, OBS_DIM, dtype=torch.float64)
    obs[:, 28:30] = torch.tensor([1.0, 2.0], dtype=torch.float64)
    obs[:, 0] = torch.tensor([1e-4, -1e-4, 0.0], dtype=torch.float64)  # either side of the goal, and on it
    feats = goal_frame_features(obs)
    assert feats.isfinite().all()
    assert feats[:, :2].abs().max() < 1e-3
    edge = obs[:1].clone()
    edge[0, 0] = GOAL_FRAME_MIN_RADIUS
    assert goal_frame_features(edge)[0, 0].item() == pytest.approx(-1.0)  # a unit axis from the radius out


def test_module_appends_or_passes_through() -> None:
    obs = torch.randn(5, OBS_DIM)
    assert ObservationFeatures(goal_frame=False)(obs) is obs
    out = ObservationFeatures(goal_frame=True)(obs)
    assert out.shape == (5, OBS_DIM + GOAL_FRAME_DIM)
    torch.testing.assert_close(out[:, :OBS_DIM], obs)
    with pytest.raises(ValueError, match="38-entry observation"):
        ObservationFeatures(goal_frame=True).input_dim(20)
    with pytest.raises(ValueError, match="38-entry"):
        goal_frame_features(torch.zeros(2, 20))


@pytest.mark.parametrize(
    ("flags", "width"),
    [
        (["--net.goal-frame-features"], OBS_DIM + GOAL_FRAME_DIM),
        (["--net.obstacle-order", "nearest"], OBS_DIM),
        (["--net.collision-features", "--net.goal-frame-features"], OBS_DIM + GOAL_FRAME_DIM + COLLISION_DIM),
        (["--net.collision-features", "--net.range-features", "8"], OBS_DIM + COLLISION_DIM + 8),
    ],
)
def test_training_and_evaluation_see_the_features(tmp_path, flags: list[str], width: int) -> None:
    """A run with the flag trains on its input (47 entries with the goal-frame features) and checkpoints
    it; its loaded policy (eval's loader) acts on the raw 38-entry observation exactly as the trained
    agent does."""
    from curiofly.train.cli import parse_config
    from curiofly.train.evaluate import load_policy
    from curiofly.train.runner import train

    cfg = parse_config(
        ["--algo", "ppo", "--task", "l2fc", "--seed", "0", "--total-steps", "1024", "--num-envs", "8",
         "--steps-per-env", "128", "--ppo.epochs", "1", *flags, "--env-compile", "off",
         "--threads", "1", "--out", str(tmp_path), "--name", "gf", "--output.eval-episodes", "0",
         "--output.no-progress", "--output.no-tensorboard"]
    )  # fmt: skip
    result = train(cfg, echo=False)
    agent = result.agent
    assert agent.obs_rms.mean.shape == (width,)  # type: ignore[attr-defined]
    assert agent.obs_features.nearest_first == ("nearest" in flags)  # type: ignore[attr-defined]
    assert agent.obs_rms.count > 1000  # type: ignore[attr-defined]  # it absorbed the rollout's inputs
    _, policy, _ = load_policy(result.run_dir)
    obs = agent.env.reset(seed=5)[0].to(torch.float32)
    torch.testing.assert_close(policy(obs), agent.act(obs), atol=1e-6, rtol=0)


def test_nearest_first_sorts_the_slots_by_distance_stably() -> None:
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(500, OBS_DIM, generator=gen)
    obs[:, 30:37:3] = torch.randint(0, 3, (500, 3), generator=gen).double()  # distances with many ties
    out = obstacles_nearest_first(obs)
    slots, got = obs[:, 28:37].unflatten(1, (3, 3)), out[:, 28:37].unflatten(1, (3, 3))
    order = torch.argsort(slots[..., 2], dim=1, stable=True)
    expected = torch.gather(slots, 1, order[..., None].expand(-1, -1, 3))
    torch.testing.assert_close(got, expected, atol=0, rtol=0)
    assert (got[..., 2].diff(dim=1) >= 0).all()
    torch.testing.assert_close(out[:, :28], obs[:, :28], atol=0, rtol=0)  # the rest untouched
    torch.testing.assert_close(out[:, 37:], obs[:, 37:], atol=0, rtol=0)


def test_nearest_first_input_ignores_the_tasks_obstacle_order() -> None:
    """The point of the option: swapping the task's obstacle slots (slot 0 is always the one on the
    spawn-goal line) leaves the network's input -- goal-frame features included -- unchanged."""
    obs, _ = _flown_l2fc()
    swapped = obs.clone()
    for perm in ([1, 0, 2], [2, 1, 0], [1, 2, 0]):
        cols = torch.tensor([28 + 3 * j + k for j in perm for k in range(3)])
        swapped[:, 28:37] = obs[:, cols]
        for goal_frame in (False, True):
            features = ObservationFeatures(goal_frame, nearest_first=True)
            torch.testing.assert_close(features(swapped), features(obs), atol=0, rtol=0)
    assert not torch.equal(ObservationFeatures(False)(swapped), ObservationFeatures(False)(obs))


def test_obstacle_order_comes_from_the_net_config() -> None:
    from curiofly.nets.config import NetConfig

    assert ObservationFeatures.of(NetConfig(obstacle_order="nearest")).nearest_first
    assert not ObservationFeatures.of(NetConfig()).nearest_first
    with pytest.raises(ValueError, match="obstacle_order must be 'task', 'nearest' or 'shuffle'"):
        NetConfig(obstacle_order="sorted")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="obstacle_order needs the task's 38-entry"):
        ObservationFeatures(False, nearest_first=True).input_dim(26)


def test_collision_features_are_the_closest_approach_of_a_straight_flight() -> None:
    """From the env's true state (world position and velocity, obstacle centres), by brute force over
    t in [0, horizon]: the smallest XY distance to each centre while flying on at the present velocity,
    and when it happens."""
    obs, state = _flown_l2fc()
    got = collision_features(obs).unflatten(-1, (3, 2))  # (N, 3, (miss, t))
    far = obs[:, :2].norm(dim=-1) > GOAL_FRAME_MIN_RADIUS  # where the goal frame is a rotation
    moving = state.vehicle.vel.double()[:, :2].norm(dim=-1) > 0.05
    keep = far & moving
    assert keep.sum() > 30
    t = torch.linspace(0.0, COLLISION_HORIZON, 30001, dtype=torch.float64)  # (K,) 0.1 ms steps
    pos, vel = state.vehicle.pos.double()[:, :2], state.vehicle.vel.double()[:, :2]
    path = pos[:, None, :] + vel[:, None, :] * t[None, :, None]  # (N, K, 2)
    for j in range(3):
        dist = (path - state.obstacles[:, j].double()[:, None, :]).norm(dim=-1)  # (N, K)
        miss, at = dist.min(dim=1)
        # the features see the observation's rounded position and its goal frame (to ~0.01 m / 5 m)
        torch.testing.assert_close(got[keep, j, 0], miss[keep], atol=0.05, rtol=0)
        torch.testing.assert_close(got[keep, j, 1], t[at][keep], atol=0.05, rtol=0.02)
    assert (got[keep, :, 1] > 0).any() and (got[keep, :, 1] < COLLISION_HORIZON).any()


def test_collision_features_when_hovering_and_in_the_module() -> None:
    """At rest the miss distance is the obstacle's distance (no course to predict from); the module
    appends the six entries after the goal-frame features, or alone."""
    obs, _ = _flown_l2fc()
    still = obs.clone()
    still[:, 3:6] = 0.0
    got = collision_features(still).unflatten(-1, (3, 2))
    torch.testing.assert_close(got[..., 0], still[:, 30:37:3], atol=1e-5, rtol=0)  # (float32 entries)
    both = ObservationFeatures(goal_frame=True, collision=True)
    out = both(obs)
    assert out.shape[-1] == both.input_dim(OBS_DIM) == OBS_DIM + GOAL_FRAME_DIM + COLLISION_DIM
    torch.testing.assert_close(out[:, OBS_DIM + GOAL_FRAME_DIM :], collision_features(obs), atol=0, rtol=0)
    alone = ObservationFeatures(goal_frame=False, collision=True)(obs)
    torch.testing.assert_close(alone[:, OBS_DIM:], collision_features(obs), atol=0, rtol=0)


def _flying_left_turn(obstacle_goal_frame: tuple[float, float]) -> torch.Tensor:
    """At x = 5 m (the goal frame's x is world -x, its y world -y), level and facing the goal, at 2 m/s
    forwards, gaining 1 m/s^2 to the left: a left turn at 0.5 rad/s on a circle of radius 4 m."""
    obs = torch.zeros(38)
    obs[0] = 5.0
    obs[9:18] = torch.eye(3).flatten()
    obs[3], obs[7] = 2.0, 0.01 * 1.0  # the change over one 0.01 s step
    along, across = obstacle_goal_frame
    obs[28:31] = torch.tensor([-along, -across, math.hypot(along, across)])
    obs[31:34] = torch.tensor([-1.0, 9.0, math.hypot(1.0, 9.0)])  # far off to the right
    obs[34:37] = torch.tensor([5.0, 0.0, 5.0])  # behind
    return obs


def test_the_turning_path_reaches_an_obstacle_on_the_arc_that_the_straight_line_misses() -> None:
    radius, theta = 4.0, 1.0  # 1 rad round the circle: after 2.0 s at 0.5 rad/s
    on_arc = (radius * math.sin(theta), radius * (1.0 - math.cos(theta)))
    obs = _flying_left_turn(on_arc)
    turning = collision_features(obs, turning=True).unflatten(-1, (3, 2))
    straight = collision_features(obs).unflatten(-1, (3, 2))
    assert turning[0].tolist() == pytest.approx([0.0, 2.0], abs=1e-4)  # a hit ahead, in 2 s
    assert straight[0, 0].item() == pytest.approx(on_arc[1], abs=1e-4)  # the straight line passes 1.84 m off
    mirrored = collision_features(_flying_left_turn((on_arc[0], -on_arc[1])), turning=True)
    assert mirrored[0].item() > 1.5  # the same obstacle on the right: the left turn misses it


def test_the_turning_path_without_a_turn_is_the_straight_line() -> None:
    from curiofly.nets.obs_features import TURNING_STEP, turn_rate

    obs = _flying_left_turn((3.0, 0.7))
    obs[7] = 0.0  # no acceleration: no turn
    assert turn_rate(obs).item() == 0.0
    turning = collision_features(obs, turning=True).unflatten(-1, (3, 2))
    straight = collision_features(obs).unflatten(-1, (3, 2))
    torch.testing.assert_close(turning[:, 0], straight[:, 0], atol=1e-5, rtol=0)  # the sample hits t = 1.5
    assert (turning[:, 1] - straight[:, 1]).abs().max() <= TURNING_STEP / 2 + 1e-6


def test_the_turning_path_is_a_setting_of_the_collision_features() -> None:
    features = ObservationFeatures.of(NetConfig(collision_features=True, collision_path="turning"))
    assert features.turning and features.collision
    obs = _flying_left_turn((3.0, 1.0)).expand(2, 38)
    torch.testing.assert_close(features(obs)[:, 38:], collision_features(obs, turning=True), atol=0, rtol=0)
    with pytest.raises(ValueError, match="collision_path 'turning' needs collision_features"):
        NetConfig(collision_path="turning")
    with pytest.raises(ValueError, match="collision_path must be"):
        NetConfig(collision_features=True, collision_path="curved")  # type: ignore[arg-type]


def _rays_marched(obs: torch.Tensor, rays: int, step: float = 1e-3) -> torch.Tensor:
    """The first distance (m, capped at the reach) at which each ray's point comes within the hit
    radius of an obstacle centre, marched in ``step`` along world-frame directions at the bearing to
    the goal plus k 2 pi / rays: (N, rays)."""
    pos = obs[:, 0:2]
    bearing = torch.atan2(-pos[:, 1], -pos[:, 0])  # (N,)
    centres = pos.unsqueeze(1) + obs[:, 28:37].unflatten(1, (3, 3))[..., :2]  # (N, 3, 2) world
    s = torch.arange(0.0, RANGE_MAX + step / 2, step, dtype=obs.dtype)  # (S,)
    out = torch.full((obs.shape[0], rays), RANGE_MAX, dtype=obs.dtype)
    for k in range(rays):
        a = bearing + 2 * math.pi * k / rays
        d = torch.stack((torch.cos(a), torch.sin(a)), dim=-1)  # (N, 2)
        points = pos[:, None, :] + s[None, :, None] * d[:, None, :]  # (N, S, 2)
        near = (points[:, :, None, :] - centres[:, None]).norm(dim=-1).amin(-1) < RANGE_HIT_RADIUS
        first = torch.where(near.any(1), near.float().argmax(1), s.numel() - 1)
        out[:, k] = torch.where(near.any(1), s[first], torch.full_like(out[:, k], RANGE_MAX))
    return out


def test_range_features_are_the_distances_the_rays_reach() -> None:
    """On flown L2FC observations: each proximity is 1 - d / reach, with d where a ray marched in
    1 mm steps from the vehicle first enters an obstacle's hit circle (the task's 0.65 m)."""
    obs, _ = _flown_l2fc(steps=60, n=64)
    obs = obs[obs[:, 0:2].norm(dim=-1) > RANGE_FADE_RADIUS]  # outside the fade
    rays = 12
    got = range_features(obs, rays)
    expected = 1.0 - _rays_marched(obs, rays) / RANGE_MAX
    torch.testing.assert_close(got, expected, atol=1.5e-3 / RANGE_MAX, rtol=0)
    assert (got > 0.05).sum() > 10 and (got == 0).sum() > 10  # both near obstacles and clear rays are checked


def test_range_features_ignore_the_obstacle_order_and_turn_with_the_scene() -> None:
    obs, _ = _flown_l2fc(steps=20, n=32)
    features = ObservationFeatures(False, range_rays=16)
    base = features(obs)
    assert (base[:, OBS_DIM:] > 0).any()
    for perm in ([1, 0, 2], [2, 1, 0], [1, 2, 0]):
        swapped = obs.clone()
        swapped[:, 28:37] = obs[:, torch.tensor([28 + 3 * j + k for j in perm for k in range(3)])]
        torch.testing.assert_close(features(swapped)[:, OBS_DIM:], base[:, OBS_DIM:], atol=0, rtol=0)
    a = 0.7
    rz = torch.tensor([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]], dtype=obs.dtype)
    turned = obs.clone()
    turned[:, 0:2] = obs[:, 0:2] @ rz.T
    for j in range(3):
        turned[:, 28 + 3 * j : 30 + 3 * j] = obs[:, 28 + 3 * j : 30 + 3 * j] @ rz.T
    torch.testing.assert_close(range_features(turned, 16), base[:, OBS_DIM:], atol=1e-9, rtol=0)


def test_range_features_fade_to_zero_at_the_goal_and_read_one_inside_a_circle() -> None:
    obs = torch.zeros(4, OBS_DIM, dtype=torch.float64)
    obs[:, 28:31] = torch.tensor([1.2, 0.0, 1.2], dtype=torch.float64)  # an obstacle 1.2 m along +x
    obs[:, 31:37] = torch.tensor([9.0, 9.0, 12.7, 9.0, -9.0, 12.7], dtype=torch.float64)  # out of reach
    obs[:, 0] = torch.tensor([0.0, -1e-4, -0.5, -RANGE_FADE_RADIUS], dtype=torch.float64)
    got = range_features(obs, 4)  # ray 0 points at the goal, +x here (x < 0)
    assert got.isfinite().all()
    full = 1.0 - (1.2 - RANGE_HIT_RADIUS) / RANGE_MAX
    assert got[:, 0].tolist() == pytest.approx([0.0, 1e-4 * full, 0.5 * full, full], abs=1e-9)
    assert got[:, 1:].abs().max() == 0.0
    inside = obs[3:].clone()
    inside[0, 28:31] = torch.tensor([0.1, -0.3, 0.316], dtype=torch.float64)  # within 0.65 m: a crash
    assert range_features(inside, 4).tolist() == [[1.0, 1.0, 1.0, 1.0]]


def test_range_features_come_from_the_net_config() -> None:
    features = ObservationFeatures.of(NetConfig(collision_features=True, range_features=24))
    assert features.range_rays == 24 and features.input_dim(OBS_DIM) == OBS_DIM + COLLISION_DIM + 24
    obs = torch.randn(3, OBS_DIM)
    torch.testing.assert_close(features(obs)[:, OBS_DIM + COLLISION_DIM :], range_features(obs, 24))
    with pytest.raises(ValueError, match="range_features must be"):
        NetConfig(range_features=-1)
    with pytest.raises(ValueError, match="range_features needs the task's 38-entry"):
        ObservationFeatures(False, range_rays=4).input_dim(20)


def test_range_features_read_zero_without_obstacles() -> None:
    """Hover's observation has three empty obstacle slots (zeros): no ray sees anything, so the features
    are constant zeros there (the normaliser maps them to 0) and change nothing Hover learns."""
    env = make_env("hover", num_envs=8, compile=False)
    obs, _ = env.reset(seed=0)
    gen = torch.Generator().manual_seed(0)
    for _ in range(30):
        obs = env.step(torch.rand((8, 4), generator=gen) * 2 - 1)[0]
        assert torch.equal(range_features(obs, 24), torch.zeros(8, 24))


def test_range_features_of_a_float32_observation_are_its_float64_ones_rounded() -> None:
    """Where a ray grazes a circle the entry distance has an infinite slope: computed in float32 the
    proximity moves by 7.7e-6 here (by up to 1.4e-5 on real flights, more than the exports' 1e-5), so it
    is computed in float64."""
    obs = torch.zeros(1, OBS_DIM)
    obs[0, 0:2] = torch.tensor([6.1234567, -3.7654321])  # a generic position, far from the goal
    ux, uy = (-obs[0, 0:2].double() / obs[0, 0:2].double().norm()).tolist()
    along, miss = 2.0, RANGE_HIT_RADIUS - 3e-7  # ray 0 passes 3e-7 m inside the circle's edge
    dx, dy = along * ux - miss * uy, along * uy + miss * ux  # world offset of that goal-frame point
    obs[0, 28:31] = torch.tensor([dx, dy, math.hypot(dx, dy)])
    exact = range_features(obs.double(), 4)
    got = range_features(obs, 4)
    assert got.dtype == torch.float32 and exact[0, 0] > 0.5  # the ray meets the circle
    assert (got.double() - exact).abs().max() <= 1e-7
