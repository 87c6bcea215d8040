"""agents.stats: the IQM and the stratified bootstrap against hand computations."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from agents.stats import interval_estimate, iqm, stratified_bootstrap_ci


def test_iqm_drops_a_quarter_from_each_end():
    # 8 scores: drop 2 from each end of the sorted list, average 3, 4, 5, 6
    assert iqm(np.array([8, 1, 7, 2, 6, 3, 5, 4])) == 4.5
    # 10 scores: floor(10/4) = 2 dropped each side: mean of 3..8 (an outlier changes nothing)
    assert iqm(np.array([1, 2, 3, 4, 5, 6, 7, 8, 9, 1000.0])) == pytest.approx(5.5)
    # a matrix is flattened (runs x tasks together, as rliable does)
    assert iqm(np.array([[1, 2], [3, 4]])) == pytest.approx(2.5)  # n=4: drop 1 each side
    assert iqm(np.array([7.0])) == 7.0
    with pytest.raises(ValueError, match="NaN"):
        iqm(np.array([1.0, np.nan]))


def test_iqm_equals_scipy_trim_mean():
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(3)
    for n in (5, 12, 37, 100):
        x = rng.normal(size=n)
        assert iqm(x) == pytest.approx(float(stats.trim_mean(x, 0.25)), rel=1e-12)


def _exact_stratified_quantiles(scores: np.ndarray, q: list[float]) -> list[float]:
    """Hand computation: enumerate every equally likely per-column resample of the runs."""
    n_runs, n_tasks = scores.shape
    column_draws = [list(itertools.product(range(n_runs), repeat=n_runs))] * n_tasks
    values = sorted(
        float(np.mean([scores[list(rows), t] for t, rows in enumerate(choice)]))
        for choice in itertools.product(*column_draws))
    cdf = np.arange(1, len(values) + 1) / len(values)
    return [values[int(np.searchsorted(cdf, p))] for p in q]


def test_stratified_bootstrap_resamples_runs_within_each_task():
    # 2 runs x 2 tasks, statistic = mean: the 16 resamples give (by hand) the values
    # 5 (1/16), 5.5 (1/8), 6 (1/16), 7.5 (1/8), 8 (1/4), 8.5 (1/8), 10 (1/16), 10.5 (1/8),
    # 11 (1/16): the 10th and 90th percentiles are 5.5 and 10.5.
    scores = np.array([[0.0, 10.0], [2.0, 20.0]])
    assert _exact_stratified_quantiles(scores, [0.1, 0.9]) == [5.5, 10.5]
    low, high = stratified_bootstrap_ci(scores, np.mean, reps=20_000, confidence=0.8, seed=1)
    assert (low, high) == (5.5, 10.5)
    # resampling whole runs (not stratified) would put 1/4 of the mass on 5 and give low = 5


def test_a_runs_episodes_are_resampled_together():
    # 2 runs x 1 task x 2 episodes, statistic = mean: whole runs are drawn, so the outcomes are
    # (run 0, run 0) = 1, mixed = 6, (run 1, run 1) = 11 with p = 1/4, 1/2, 1/4 (by hand);
    # the 10th and 90th percentiles are 1 and 11 (episodes drawn apart would give 1.5, 10.5)
    scores = np.array([[[0.0, 2.0]], [[10.0, 12.0]]])
    assert stratified_bootstrap_ci(scores, np.mean, reps=20_000, confidence=0.8) == (1.0, 11.0)
    est = interval_estimate(scores, reps=2000)
    assert (est.n_runs, est.n_tasks, est.n_episodes, est.resampled) == (2, 1, 2, "runs")
    assert est.iqm == iqm(np.array([0.0, 2.0, 10.0, 12.0])) == 6.0


def test_bootstrap_is_reproducible_with_its_fixed_seed():
    rng = np.random.default_rng(0)
    scores = rng.normal(size=(5, 40))
    a = stratified_bootstrap_ci(scores, reps=500)
    b = stratified_bootstrap_ci(scores, reps=500)
    c = stratified_bootstrap_ci(scores, reps=500, seed=9)
    assert a == b and a != c
    assert a[0] < iqm(scores) < a[1]


def test_one_run_resamples_episodes():
    episodes = np.array([[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]])
    est = interval_estimate(episodes, reps=2000)
    assert est.resampled == "episodes" and est.n_runs == 1 and est.n_tasks == 8
    assert est.iqm == 4.5 and est.ci_low < 4.5 < est.ci_high  # episodes vary
    runs = interval_estimate(np.array([[1.0, 2.0], [1.0, 2.0]]), reps=200)
    assert runs.resampled == "runs" and runs.ci_low == runs.ci_high == 1.5  # identical runs


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="n_runs, n_tasks"):  # 1-D: runs of what?
        stratified_bootstrap_ci(np.ones(3))
    with pytest.raises(ValueError, match="confidence"):
        stratified_bootstrap_ci(np.ones((2, 2)), confidence=1.5)
