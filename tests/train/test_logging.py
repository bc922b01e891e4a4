"""Episode statistics, metrics files and the evaluation of a policy (fake env)."""

import csv
import math

import numpy as np
import pytest
import torch

from curiofly.storage.episode_stats import EpisodeStatsBuffer
from curiofly.train.evaluate import evaluate_policy
from curiofly.train.logger import MetricsLogger, read_metrics


def test_episode_means_only_over_finished_episodes():
    stats = EpisodeStatsBuffer(2, 2)
    for t, done in enumerate(([True, False], [False, True])):
        d = torch.tensor(done)
        info = {
            "episode": {"done": d, "return": torch.tensor([10.0 * (t + 1), 99.0]), "crashed": torch.ones(2),
                        "dist_obstacles": torch.full((2,), float("nan"))},
            "reward_terms": {"r_pos": torch.tensor([1.0, 3.0])},
        }  # fmt: skip
        stats.record(t, info, d)
    out = stats.summarize()
    assert out["episode/count"] == 2.0
    assert out["episode/return"] == (10.0 + 99.0) / 2  # copy 0 at t=0 (10), copy 1 at t=1 (99)
    assert out["episode/failed_fly"] == 1.0 and math.isnan(out["episode/dist_obstacles"])
    assert out["reward/r_pos"] == 2.0


def test_crash_reasons_become_one_rate_each_over_the_ended_episodes():
    from curiofly.envs.termination import CRASH_GROUND, CRASH_OBSTACLE, CRASH_REASONS

    stats = EpisodeStatsBuffer(2, 3)
    steps = (
        ([True, True, False], [CRASH_GROUND, 0, 0]),
        ([False, True, True], [CRASH_GROUND, CRASH_OBSTACLE, 0]),
    )
    for t, (done, code) in enumerate(steps):
        d = torch.tensor(done)
        info = {"episode": {"done": d, "crashed": torch.tensor(code) > 0, "crash_reason": torch.tensor(code)}}
        stats.record(t, info, d)
    out = stats.summarize()
    # four episodes ended: a ground crash, a success (code 0), an obstacle crash, a success; copy 0's
    # code at t = 1 belongs to no ended episode
    assert out["episode/count"] == 4.0
    assert out["episode/crash_ground"] == 0.25 and out["episode/crash_obstacle"] == 0.25
    assert out["episode/crash_tilt"] == 0.0 and "episode/crash_reason" not in out
    assert {f"episode/crash_{name}" for name in CRASH_REASONS.values() if name != "none"} <= set(out)
    assert out["episode/failed_fly"] == 0.5


def test_logger_widens_csv_and_keeps_nan_empty(tmp_path):
    log = MetricsLogger(tmp_path, tensorboard=False)
    log.log(1, 100, 1.0, {"a": 1.0})
    log.log(2, 200, 2.0, {"a": float("nan"), "b": 2.0})
    rows = list(csv.DictReader(open(tmp_path / "metrics.csv")))
    assert rows[0]["b"] == "" and rows[1]["a"] == "" and rows[1]["b"] == "2.0"
    assert read_metrics(tmp_path)[1]["a"] is None
    resumed = MetricsLogger(tmp_path, tensorboard=False, resume_iteration=1)
    assert [r["iteration"] for r in resumed.rows] == [1]


def test_evaluate_policy_counts_first_episodes_and_records_trajectories(fake_env_cls):
    env = fake_env_cls(3, time_limit=12)
    result = evaluate_policy(lambda obs: torch.zeros(obs.shape[0], 4), env, episodes=5, trajectories=2)
    s = result.summary
    assert s["episodes"] == 5 and 0.0 <= s["success_rate"] <= 1.0 and "mean_err_x" in s
    assert s["success_rate"] + s["crash_rate"] + s["timeout_rate"] == 1.0
    tr = result.trajectories
    assert tr["positions"].shape[0] == 2 and tr["positions"].shape[2] == 3
    first_len = tr["lengths"][0]
    assert (
        np.isfinite(tr["positions"][0, :first_len]).all() and np.isnan(tr["positions"][0, first_len:]).all()
    )
    assert tr["obstacles"].shape == (2, 3, 2) and np.allclose(tr["obstacles"][0, 0], [3.0, 3.0], atol=1e-5)


def test_evaluate_policy_rates_count_each_outcome_where_it_happened():
    """Per copy kind: success, altitude crash, obstacle hit, time limit; 8 episodes = 2 rounds of 4."""
    from .conftest import OutcomeEnv

    s = evaluate_policy(lambda obs: torch.zeros(obs.shape[0], 4), OutcomeEnv(4), episodes=8).summary
    assert s["episodes"] == 8
    assert s["success_rate"] == 0.25
    assert s["crash_rate"] == 0.5  # the obstacle hit is a crash too
    assert s["obstacle_hit_rate"] == 0.25
    assert s["timeout_rate"] == 0.25
    assert s["crash_altitude_rate"] == 0.25 and s["crash_obstacle_rate"] == 0.25
    assert s["mean_length"] == (3 + 2 + 2 + 4) / 4
    assert s["mean_return"] == pytest.approx((50.2 - 9.9 - 9.9 + 0.4) / 4)


def test_evaluate_policy_trajectories_record_how_each_flight_ended():
    """The recorded trajectories carry each copy's first outcome, crash reason code included (for plots)."""
    from .conftest import OutcomeEnv

    tr = evaluate_policy(
        lambda obs: torch.zeros(obs.shape[0], 4), OutcomeEnv(4), 4, trajectories=4
    ).trajectories
    assert tr["success"].tolist() == [True, False, False, False]
    assert tr["crashed"].tolist() == [False, True, True, False]
    assert tr["obstacle_hit"].tolist() == [False, False, True, False]
    assert tr["crash_reason"].tolist() == [0, 1, 5, 0] and tr["crash_reason"].dtype == np.int64
    assert tr["lengths"].tolist() == [4, 3, 3, 5]  # the spawn plus one observation per step


def test_evaluation_reports_how_the_successful_episodes_arrived() -> None:
    """Steps to success and the final |yaw error|: the episodes' own lengths and last observations."""
    import math

    from curiofly.train.evaluate import evaluate_policy

    class Arrives:  # every copy succeeds on its 3rd step with yaw error 0.2 rad in its last observation
        num_envs, device = 2, torch.device("cpu")

        def reset(self, seed=None):
            self.t = 0
            return torch.zeros(2, 38), {}

        def step(self, action):
            self.t += 1
            done = torch.full((2,), self.t % 3 == 0)
            final = torch.zeros(2, 38)
            final[:, 9], final[:, 12] = math.cos(0.2), math.sin(0.2)
            zero = torch.zeros(2)
            ep = {"done": done, "return": zero + 1, "length": zero + 3, "crashed": zero,
                  "obstacle_hit": zero, "success": done.float()}  # fmt: skip
            info = {"final_obs": final, "episode": ep}
            return torch.zeros(2, 38), zero, done, torch.zeros(2, dtype=torch.bool), info

    s = evaluate_policy(lambda o: torch.zeros(o.shape[0], 4), Arrives(), episodes=4, trajectories=0).summary
    assert s["success_rate"] == 1.0 and s["success_mean_length"] == 3.0
    assert s["success_mean_final_yaw_error"] == pytest.approx(0.2, abs=1e-6)
