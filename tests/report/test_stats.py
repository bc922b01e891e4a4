"""The report's statistics against hand computations on fixed data (rliable underneath)."""

from __future__ import annotations

import numpy as np
import pytest

from curiofly.report.stats import (
    iqm_with_ci,
    performance_profiles,
    probability_of_improvement,
    sample_efficiency,
)

pytest.importorskip("rliable")


def test_iqm_is_the_mean_of_the_middle_half_and_its_ci_contains_it() -> None:
    scores = np.array([0.9, 0.1, 0.5, 0.3, 0.6, 0.2, 10.0, -5.0])  # sorted: -5 .1 .2 .3 .5 .6 .9 10
    est = iqm_with_ci({"a": scores}, reps=500, seed=3)["a"]
    assert est.value == pytest.approx((0.2 + 0.3 + 0.5 + 0.6) / 4)  # the outliers are cut
    assert est.low <= est.value <= est.high
    assert est.low > -5.0 and est.high < 10.0
    again = iqm_with_ci({"a": scores}, reps=500, seed=3)["a"]
    assert again == est  # seeded: the same interval every time


def test_probability_of_improvement_of_a_dominating_arm_is_one() -> None:
    scores = {
        "hcm": np.array([0.8, 0.9, 0.7]),
        "ppo": np.array([0.1, 0.2, 0.3, 0.0]),
        "same": np.full(3, 0.8),
    }
    poi = probability_of_improvement(scores, "hcm", reps=300, seed=0)
    assert set(poi) == {"ppo", "same"}
    assert poi["ppo"].value == 1.0 and poi["ppo"].low == 1.0 and poi["ppo"].high == 1.0
    # against 0.8, 0.8, 0.8: wins 1 (0.9), ties 1 (0.8, counts half), loses 1 (0.7) per run: 1.5 / 3
    assert poi["same"].value == pytest.approx(0.5)
    reverse = probability_of_improvement(scores, "ppo", reps=300, seed=0)
    assert reverse["hcm"].value == 0.0


def test_performance_profile_counts_runs_above_each_threshold() -> None:
    taus = np.array([0.0, 0.25, 0.5, 0.75])
    profiles, cis = performance_profiles({"a": np.array([0.1, 0.4, 0.6, 0.9])}, taus, reps=300, seed=0)
    np.testing.assert_allclose(profiles["a"], [1.0, 0.75, 0.5, 0.25])
    assert cis["a"].shape == (2, 4)
    assert np.all(cis["a"][0] <= profiles["a"]) and np.all(profiles["a"] <= cis["a"][1])


def test_sample_efficiency_is_rliables_iqm_at_each_point() -> None:
    from rliable import metrics

    rng = np.random.default_rng(0)
    curves = rng.normal(size=(8, 5))  # 8 runs, 5 points of training
    points, cis = sample_efficiency({"a": curves}, reps=200, seed=0)
    expected = [metrics.aggregate_iqm(curves[:, None, k]) for k in range(5)]
    np.testing.assert_allclose(points["a"], expected)
    assert cis["a"].shape == (2, 5) and np.all(cis["a"][0] <= cis["a"][1])
