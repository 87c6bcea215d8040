"""Aggregate statistics of RL results with interval estimates (the rliable approach).

Agarwal et al., *Deep RL at the edge of the statistical precipice* (NeurIPS 2021), recommend
reporting the **interquartile mean** (IQM) of all run × task scores with a **stratified
bootstrap** confidence interval instead of a mean over a handful of seeds. Both are
implemented here (NumPy only), for a score matrix ``scores[run, task]``:

* :func:`iqm` — the mean of the middle 50 %: sort the n scores, drop ``⌊n/4⌋`` from each end
  (``scipy.stats.trim_mean(x, 0.25)``), average the rest.
* :func:`stratified_bootstrap_ci` — each of ``reps`` replicates resamples, **independently for
  every task (column)**, ``n_runs`` runs with replacement, and applies the statistic to the
  resampled matrix; the interval is the (α/2, 1 − α/2) percentile of the replicates. The tasks
  are kept fixed (they are strata); only the runs vary. A fixed ``seed`` makes the interval
  reproducible.

In :mod:`agents.compare`, a run is one training seed and a task one evaluation seed (the same
seeds for every case). A scripted controller is one run per evaluation seed, so there the
resampling unit is the episode instead: :func:`interval_estimate` treats a one-row matrix as
``n`` runs of one task.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["BOOTSTRAP_SEED", "Estimate", "interval_estimate", "iqm", "stratified_bootstrap_ci"]

BOOTSTRAP_SEED = 0
BOOTSTRAP_REPS = 10_000


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean of every entry of ``scores``: the 25 %-trimmed mean.

    ``⌊n/4⌋`` scores are dropped from each end of the sorted n scores (as
    ``scipy.stats.trim_mean(scores, 0.25, axis=None)``). NaN is an error.
    """
    x = np.sort(np.asarray(scores, dtype=np.float64).ravel())
    if x.size == 0:
        raise ValueError("iqm of no scores")
    if np.isnan(x).any():
        raise ValueError("iqm: scores contain NaN")
    cut = int(0.25 * x.size)
    return float(x[cut: x.size - cut].mean())


def stratified_bootstrap_ci(
    scores: np.ndarray,
    statistic: Callable[[np.ndarray], float] = iqm,
    *,
    reps: int = BOOTSTRAP_REPS,
    confidence: float = 0.95,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float]:
    """Percentile interval of ``statistic`` under the stratified bootstrap (module docstring).

    Args:
        scores: ``(n_runs, n_tasks)``; each column is a stratum whose runs are resampled.
        statistic: maps a resampled ``(n_runs, n_tasks)`` matrix to a number (default IQM).
        reps: bootstrap replicates.
        confidence: the interval's coverage (0.95: the 2.5 and 97.5 percentiles).
        seed: the bootstrap's random seed (a ``numpy.random.default_rng`` stream).
    """
    x = np.asarray(scores, dtype=np.float64)
    if x.ndim != 2 or x.size == 0:
        raise ValueError(f"scores must be a non-empty (n_runs, n_tasks) matrix, got {x.shape}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if reps < 1:
        raise ValueError(f"reps must be >= 1, got {reps!r}")
    n_runs, n_tasks = x.shape
    rng = np.random.default_rng(seed)
    columns = np.arange(n_tasks)
    values = np.empty(reps)
    for r in range(reps):
        rows = rng.integers(0, n_runs, size=(n_runs, n_tasks))  # per column, independently
        values[r] = statistic(x[rows, columns])
    alpha = 1.0 - confidence
    low, high = np.percentile(values, [100 * alpha / 2, 100 * (1 - alpha / 2)])
    return float(low), float(high)


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its interval, and what it was computed from."""

    iqm: float
    ci_low: float
    ci_high: float
    mean: float
    median: float
    n_runs: int
    n_tasks: int
    resampled: str  # "runs" (stratified by task) or "episodes" (one run)

    def to_dict(self) -> dict[str, float | int | str]:
        return asdict(self)


def interval_estimate(scores: np.ndarray, *, reps: int = BOOTSTRAP_REPS,
                      confidence: float = 0.95, seed: int = BOOTSTRAP_SEED) -> Estimate:
    """IQM, its stratified-bootstrap interval, mean and median of ``scores[run, task]``.

    A matrix of one run (a scripted controller: one episode per evaluation seed) has no run to
    resample; it is read as ``n_tasks`` runs of one task, so the interval resamples episodes.
    """
    x = np.asarray(scores, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"scores must be (n_runs, n_tasks), got shape {x.shape}")
    resampled = "runs"
    matrix = x
    if x.shape[0] == 1:
        matrix, resampled = x.reshape(-1, 1), "episodes"
    low, high = stratified_bootstrap_ci(matrix, iqm, reps=reps, confidence=confidence, seed=seed)
    return Estimate(iqm=iqm(x), ci_low=low, ci_high=high, mean=float(x.mean()),
                    median=float(np.median(x)), n_runs=int(x.shape[0]), n_tasks=int(x.shape[1]),
                    resampled=resampled)
