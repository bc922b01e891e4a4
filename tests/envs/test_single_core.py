"""The single env's fast path (numba) against `BatchedQuadEnv` with N = 1: same seed, same actions.

Tolerances. float64 state: the two paths do the same IEEE float64 arithmetic up to the order of a few
sums, so observations agree to 1e-6 (the float32 cast at the Gymnasium edge dominates) and every event is
identical. float32 state (the default): the batched env computes in float32, the fast path in float64
and stores float32 after each step, so each step differs by float32 rounding (~1e-7 relative) and the
difference grows along the flight (docs/simulator.md gives the measured size, well inside the bound).
The bound is 1e-3, with one rounding quantum (0.01 m) more on the rounded position, which a difference of
1e-6 can flip; events (terminated, truncated, crash reason, success) must still be identical.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

import curiofly.envs  # noqa: F401  (registers the ids)
from curiofly.config import HoverConfig, L2FCConfig, SimConfig, VehicleConfig
from curiofly.envs import EPISODE_KEYS, BatchedQuadEnv
from curiofly.envs.gym_env import QuadEnv
from curiofly.envs.single_core import IMPLEMENTED, unsupported_fields

pytest.importorskip("numba")

F32_TOL = 1e-3
F64_TOL = 1e-6


def _drive(
    fast: QuadEnv, batched: BatchedQuadEnv, steps: int, seed: int, reset_at: int = -1, low: float = -1.0
) -> dict[str, Any]:
    """Step both with the same random actions; the single env resets where an episode ends (and at step
    ``reset_at``), as a Gymnasium loop does; the batched env resets itself (and is reset at ``reset_at``)."""
    rng = np.random.default_rng(seed)
    obs_f, _ = fast.reset(seed=seed)
    obs_b = batched.reset(seed=seed)[0][0].numpy().astype(np.float32)
    np.testing.assert_array_equal(obs_f, obs_b)
    rows: dict[str, list[Any]] = {"obs": [], "events": [], "terms": [], "episodes": [], "rewards": []}
    for t in range(steps):
        if t == reset_at:
            obs_f, _ = fast.reset()
            obs_b = batched.reset()[0][0].numpy().astype(np.float32)
            np.testing.assert_array_equal(obs_f, obs_b)
        action = rng.uniform(low, 1.0, 4).astype(np.float32)
        obs_f, rew_f, term_f, trunc_f, info_f = fast.step(action)
        obs, rew, term, trunc, info = batched.step(torch.from_numpy(action[None]))
        done = bool(term[0] or trunc[0])
        obs_b = (info["final_obs"] if done else obs)[0].numpy().astype(np.float32)
        rows["obs"].append((obs_f, obs_b))
        assert isinstance(rew_f, float)
        rows["rewards"].append((rew_f, float(rew[0])))
        rows["events"].append(((term_f, trunc_f), (bool(term[0]), bool(trunc[0]))))
        assert set(info_f) == ({"reward_terms", "episode"} if done else {"reward_terms"})
        assert list(info_f["reward_terms"]) == list(info["reward_terms"])
        rows["terms"].append(
            (list(info_f["reward_terms"].values()), [float(v[0]) for v in info["reward_terms"].values()])
        )
        if done:
            assert list(info_f["episode"]) == list(EPISODE_KEYS)
            rows["episodes"].append((info_f["episode"], {k: v[0].item() for k, v in info["episode"].items()}))
            obs_f, _ = fast.reset()
            np.testing.assert_array_equal(obs_f, obs[0].numpy().astype(np.float32))  # the same next start
    return rows


def _check(rows: dict[str, Any], tol: float, position_quantum: float) -> None:
    for t, (a, b) in enumerate(rows["obs"]):
        diff = np.abs(a - b)
        assert diff[3:].max() <= tol, (t, np.argmax(diff[3:]) + 3, diff[3:].max())
        assert diff[:3].max() <= tol + position_quantum, (t, diff[:3])
    for t, (a, b) in enumerate(rows["events"]):
        assert a == b, (t, a, b)
    for a, b in rows["terms"]:
        np.testing.assert_allclose(a, b, rtol=tol, atol=tol)
    for a, b in rows["rewards"]:
        assert a == pytest.approx(b, rel=tol, abs=tol)
    for a, b in rows["episodes"]:
        for key in EPISODE_KEYS:
            assert type(a[key]) is type(b[key]), key
            if isinstance(a[key], float):
                assert a[key] == pytest.approx(b[key], rel=tol, abs=tol, nan_ok=True), key
            else:
                assert a[key] == b[key], key


def _pair(cfg: Any, sim: SimConfig) -> tuple[QuadEnv, BatchedQuadEnv]:
    task = "l2fc" if isinstance(cfg, L2FCConfig) else "hover"
    fast = QuadEnv(task, config=cfg, sim=sim, fast=True)
    assert fast.fast
    return fast, BatchedQuadEnv(cfg, 1, sim=sim, compile=False, pool_size=fast.env.pool_size)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_l2fc_trajectories_match_the_batched_env(dtype: str) -> None:
    # time_limit 40: truncations; random actions: ground crashes, out of bounds etc.; a reset mid-episode.
    fast, batched = _pair(L2FCConfig(time_limit=40), SimConfig(dtype=dtype))
    rows = _drive(fast, batched, steps=300, seed=3, reset_at=150)
    reasons = [b["crash_reason"] for _, b in rows["episodes"]]
    assert len(rows["episodes"]) >= 3 and any(reasons) and not all(reasons)  # crashes and truncations
    if dtype == "float64":
        _check(rows, F64_TOL, 0.0)
        np.testing.assert_array_equal(fast.env.visitation.numpy(), batched.visitation.numpy())
    else:
        _check(rows, F32_TOL, 0.01)
        assert np.abs(fast.env.visitation.numpy() - batched.visitation.numpy()).sum() <= 4


def test_hover_success_and_truncation_match_the_batched_env() -> None:
    # A wide success region with a short hold: successes; the time limit: truncations.
    cfg = HoverConfig(success_half_width_xy=3.0, success_half_height=3.0, success_max_yaw_error=3.2,
                      hold_steps=15, time_limit=25)  # fmt: skip
    fast, batched = _pair(cfg, SimConfig())
    rows = _drive(fast, batched, steps=200, seed=1)
    outcomes = {(b["success"], b["crashed"]) for _, b in rows["episodes"]}
    assert (True, False) in outcomes
    _check(rows, F32_TOL, 0.01)


def test_obstacle_hits_and_other_settings_match_the_batched_env() -> None:
    # Obstacles hit at once (radius 2 m), action repeat 2, semi-implicit Euler in 2 substeps, the motor at
    # the control step, consecutive success hold, no position rounding.
    cfg = L2FCConfig(obstacle_radius=2.0, action_repeat=2,
                     hold_consecutive=True, obs_position_resolution=0.0, time_limit=30)  # fmt: skip
    sim = SimConfig(dtype="float64", integrator="euler", substeps=2, motor_substeps=2)
    fast, batched = _pair(cfg, sim)
    rows = _drive(fast, batched, steps=120, seed=7)
    assert any(b["obstacle_hit"] for _, b in rows["episodes"])
    _check(rows, F64_TOL, 0.0)


CRASH_CASES = {
    # spawns high and near the arena's edge, climbing: altitude and out-of-bounds crashes
    "altitude_bounds": (dict(max_altitude=3.3, spawn_z_range=(2.5, 3.0), spawn_inner_half_width=9.9,
                             ground_spawn_probability=0.0, time_limit=100), -0.2, {1, 2}),
    # a tight tilt rule up to 3.5 m: tilt crashes (and ground crashes)
    "tilt": (dict(max_altitude=3.3, max_tilt_deg=12.0, tilt_check_altitude=3.5, spawn_z_range=(2.5, 3.0),
                  spawn_inner_half_width=9.7, ground_spawn_probability=0.2, time_limit=60), 0.0, {3, 4}),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(CRASH_CASES))
def test_crash_rules_fire_alike(case: str) -> None:
    overrides, low, reasons = CRASH_CASES[case]
    fast, batched = _pair(L2FCConfig(**overrides), SimConfig(dtype="float64"))
    rows = _drive(fast, batched, steps=300, seed=0, low=low)
    assert reasons <= {b["crash_reason"] for _, b in rows["episodes"]}
    _check(rows, F64_TOL, 0.0)


def test_gymnasium_make_takes_the_fast_path_and_reset_with_a_seed_repeats() -> None:
    env = gym.make("curiofly/L2FC-v0")
    assert env.unwrapped.fast

    def run(seed: int) -> list[np.ndarray]:
        obs, _ = env.reset(seed=seed)
        out, rng = [obs], np.random.default_rng(seed)
        for _ in range(60):
            obs, reward, term, trunc, _ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
            out += [obs, np.array([reward, term, trunc])]
            if term or trunc:
                out.append(env.reset()[0])
        return out

    a, b = run(5), run(5)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_the_state_round_trips_and_bad_actions_change_nothing() -> None:
    env = QuadEnv("l2fc", fast=True)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(4, dtype=np.float32))
    before = env.state
    with pytest.raises(ValueError, match=r"\(4,\)"):
        env.step(np.array([0.0, np.inf, 0.0, 0.0], dtype=np.float32))
    after = env.state
    assert int(after.step[0]) == 5
    for x, y in zip(
        torch.utils._pytree.tree_leaves(before), torch.utils._pytree.tree_leaves(after), strict=True
    ):
        assert torch.equal(x, y)
    env._core.load(after)
    assert torch.equal(env.state.vehicle.pos, after.vehicle.pos)


def test_unimplemented_settings_fall_back_or_raise(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg, vehicle = L2FCConfig(hold_consecutive=True), VehicleConfig()
    assert unsupported_fields(cfg, SimConfig(), vehicle) == []
    # Pretend the kernel did not know hold_consecutive: a switch added later looks like this.
    monkeypatch.setitem(IMPLEMENTED, L2FCConfig, IMPLEMENTED[L2FCConfig] - {"hold_consecutive"})
    assert unsupported_fields(cfg, SimConfig(), vehicle) == ["L2FCConfig.hold_consecutive"]
    assert unsupported_fields(L2FCConfig(), SimConfig(), vehicle) == []  # at its default: fine
    with pytest.warns(UserWarning, match="hold_consecutive"):
        env = QuadEnv("l2fc", config=cfg)
    assert not env.fast
    env.reset(seed=0)
    env.step(np.zeros(4, dtype=np.float32))
    with pytest.raises(ValueError, match="hold_consecutive"):
        QuadEnv("l2fc", config=cfg, fast=True)
    assert QuadEnv("l2fc", compile=False, fast=False).fast is False


def test_render_on_the_fast_path_shows_the_episode_end() -> None:
    env = QuadEnv("l2fc", render_mode="rgb_array", ground_spawn_probability=1.0, fast=True)
    env.reset(seed=0)
    for _ in range(21):  # idle on the ground: the ground rule ends the episode at step 21
        obs, _, term, _, _ = env.step(np.full(4, -1.0, dtype=np.float32))
    assert term
    end_frame = env.render()
    env.reset()
    start_frame = env.render()
    assert end_frame.shape == start_frame.shape and end_frame.dtype == np.uint8
    assert not np.array_equal(end_frame, start_frame)  # a new spawn, new obstacles
