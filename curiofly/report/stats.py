"""The grid's statistics with rliable (Agarwal et al. 2021): IQM with stratified-bootstrap confidence
intervals, probability of improvement, performance profiles, IQM sample-efficiency curves.

Scores are (runs, tasks) matrices, one task here (the grid's task), so the stratified bootstrap
resamples runs. Every bootstrap is seeded (`_interval`), so a report's numbers are the same on every
run and machine.

Why the real rliable: rliable 1.2 (archived upstream) pins ``arch<8``, and arch 7.x fails at import
under pandas 3, so the ``grid`` extra pins ``pandas<3``; with that pin it works, and the statistics are
the library's own rather than a re-implementation that would need its own tests against it.

>>> import numpy as np
>>> iqm = iqm_with_ci({"a": np.arange(8.0)}, reps=200)["a"]
>>> round(iqm.value, 6), iqm.low <= iqm.value <= iqm.high
(3.5, True)
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

__all__ = [
    "Estimate",
    "iqm_with_ci",
    "performance_profiles",
    "probability_of_improvement",
    "sample_efficiency",
]


class Estimate(NamedTuple):
    """A point estimate with its confidence interval."""

    value: float
    low: float
    high: float


def _matrix(scores: np.ndarray) -> np.ndarray:
    """(runs,) or (runs, tasks, ...) -> (runs, tasks, ...) float."""
    scores = np.asarray(scores, dtype=np.float64)
    return scores[:, None] if scores.ndim == 1 else scores


def _interval(
    score_dict: dict, func: Callable[..., np.ndarray], reps: int, seed: int, confidence: float
) -> tuple[dict, dict]:
    """rliable's `get_interval_estimates`, seeded. rliable 1.2's bootstraps draw their indices from
    numpy's global RNG (`np.random.choice`), whatever ``random_state`` says, so the global RNG is
    seeded for the call and put back after it."""
    from rliable import library

    saved = np.random.get_state()  # noqa: NPY002 (rliable draws from it)
    np.random.seed(seed)  # noqa: NPY002
    try:
        with warnings.catch_warnings():  # arch: random_state is deprecated (rliable 1.2 passes it)
            warnings.simplefilter("ignore", FutureWarning)
            warnings.simplefilter("ignore", RuntimeWarning)  # a degenerate bootstrap (all scores equal)
            return library.get_interval_estimates(  # type: ignore[no-any-return]
                score_dict, func, reps=reps, confidence_interval_size=confidence,
                random_state=np.random.RandomState(seed),  # noqa: NPY002 (its API)
            )  # fmt: skip
    finally:
        np.random.set_state(saved)  # noqa: NPY002


def iqm_with_ci(
    scores: dict[str, np.ndarray], reps: int = 2000, seed: int = 0, confidence: float = 0.95
) -> dict[str, Estimate]:
    """Per arm: the interquartile mean of its runs' scores and its stratified-bootstrap CI.

    Args:
        scores: arm -> (runs,) or (runs, tasks) scores.
        reps: bootstrap replications.
        seed: seed of the bootstrap.
        confidence: coverage of the interval.
    """
    from rliable import metrics

    def iqm(x: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(x)])

    out = {}
    for arm, s in scores.items():  # one RandomState per arm: an arm's CI does not depend on the others
        points, cis = _interval({arm: _matrix(s)}, iqm, reps, seed, confidence)
        out[arm] = Estimate(float(points[arm][0]), float(cis[arm][0, 0]), float(cis[arm][1, 0]))
    return out


def probability_of_improvement(
    scores: dict[str, np.ndarray], target: str, reps: int = 2000, seed: int = 0, confidence: float = 0.95
) -> dict[str, Estimate]:
    """P(target > other) for each other arm (ties count half; Mann-Whitney U / runs_x runs_y), with
    stratified independent-bootstrap CIs."""
    from rliable import metrics

    out = {}
    for other, s in scores.items():
        if other == target:
            continue
        pair = {f"{target},{other}": [_matrix(scores[target]), _matrix(s)]}
        points, cis = _interval(pair, metrics.probability_of_improvement, reps, seed, confidence)
        key = f"{target},{other}"
        out[other] = Estimate(float(points[key]), float(np.ravel(cis[key])[0]), float(np.ravel(cis[key])[1]))
    return out


def performance_profiles(
    scores: dict[str, np.ndarray], taus: np.ndarray, reps: int = 2000, seed: int = 0, confidence: float = 0.95
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Per arm, the fraction of runs with a score above each tau, and its CI (2, len(taus)).

    rliable's `create_performance_profile` takes no seed; this is its score-distribution profile
    through the same seeded `get_interval_estimates` as the other statistics.
    """
    from rliable import library

    def profile(x: np.ndarray) -> np.ndarray:
        return np.asarray(library.score_distributions(x, taus), dtype=np.float64)

    profiles, cis = {}, {}
    for arm, s in scores.items():
        p, c = _interval({arm: _matrix(s)}, profile, reps, seed, confidence)
        profiles[arm], cis[arm] = p[arm], c[arm]
    return profiles, cis


def sample_efficiency(
    curves: dict[str, np.ndarray], reps: int = 2000, seed: int = 0, confidence: float = 0.95
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """IQM across runs at each of K points of training, with CIs.

    Args:
        curves: arm -> (runs, K) scores at K points of training.

    Returns:
        (arm -> (K,) IQM, arm -> (2, K) CI).
    """
    from scipy.stats import trim_mean

    def iqm_per_point(x: np.ndarray) -> np.ndarray:  # x: (runs, 1, K)
        # rliable's aggregate_iqm (trim_mean over all runs and tasks, 25 %) at each point, in one call
        return np.asarray(trim_mean(x.reshape(-1, x.shape[-1]), proportiontocut=0.25, axis=0))

    points, cis = {}, {}
    for arm, c in curves.items():
        p, ci = _interval(
            {arm: np.asarray(c, dtype=np.float64)[:, None, :]}, iqm_per_point, reps, seed, confidence
        )
        points[arm], cis[arm] = p[arm], ci[arm]
    return points, cis
