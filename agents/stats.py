"""Aggregate statistics of RL results with interval estimates (the rliable approach).

Agarwal et al., *Deep RL at the edge of the statistical precipice* (NeurIPS 2021), recommend
reporting the **interquartile mean** (IQM) of all run × task scores with a **stratified
bootstrap** confidence interval instead of a mean over a handful of seeds. Both are
implemented here (NumPy only), for scores ``scores[run, task]`` or, keeping every evaluation
episode, ``scores[run, task, episode]``:

* :func:`iqm` — the mean of the middle 50 %: sort the n scores, drop ``⌊n/4⌋`` from each end
  (``scipy.stats.trim_mean(x, 0.25)``), average the rest.
* :func:`stratified_bootstrap_ci` — each of ``reps`` replicates resamples, **independently for
  every task (column)**, ``n_runs`` runs with replacement (a run's episodes stay together), and
  applies the statistic to the resampled scores; the interval is the (α/2, 1 − α/2) percentile
  of the replicates. The tasks are kept fixed (they are strata); only the runs vary. A fixed
  ``seed`` makes the interval reproducible.

In :mod:`agents.compare` there is one task (the course), a run is one training seed and its
100 evaluation episodes stay together, so the interval reflects how much the result depends on
the training seed. A scripted controller is a single run, so :func:`interval_estimate`
resamples its episodes instead (each is an independent draw of the start and of the
controller's noise).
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
        scores: ``(n_runs, n_tasks)`` or ``(n_runs, n_tasks, n_episodes)``; each task is a
            stratum whose runs are resampled (with all their episodes).
        statistic: maps resampled scores of the same shape to a number (default IQM).
        reps: bootstrap replicates.
        confidence: the interval's coverage (0.95: the 2.5 and 97.5 percentiles).
        seed: the bootstrap's random seed (a ``numpy.random.default_rng`` stream).
    """
    x = np.asarray(scores, dtype=np.float64)
    if x.ndim not in (2, 3) or x.size == 0:
        raise ValueError("scores must be a non-empty (n_runs, n_tasks) or (n_runs, n_tasks, "
                         f"n_episodes) array, got shape {x.shape}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    if reps < 1:
        raise ValueError(f"reps must be >= 1, got {reps!r}")
    n_runs, n_tasks = x.shape[:2]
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
    n_episodes: int  # evaluation episodes per run and task
    resampled: str  # "runs" (stratified by task) or "episodes" (one run)

    def to_dict(self) -> dict[str, float | int | str]:
        return asdict(self)


def interval_estimate(scores: np.ndarray, *, reps: int = BOOTSTRAP_REPS,
                      confidence: float = 0.95, seed: int = BOOTSTRAP_SEED) -> Estimate:
    """IQM, its stratified-bootstrap interval, mean and median of ``scores[run, task, episode]``.

    A 2-D ``scores[run, task]`` is one episode per run and task. With a single run (a scripted
    controller) there is no run to resample: its episodes are read as runs of one task, so
    the interval resamples episodes.
    """
    x = np.asarray(scores, dtype=np.float64)
    if x.ndim == 2:
        x = x[:, :, None]
    if x.ndim != 3:
        raise ValueError(f"scores must be (n_runs, n_tasks[, n_episodes]), got {x.shape}")
    resampled = "runs"
    units = x
    if x.shape[0] == 1:
        units, resampled = x.reshape(-1, 1), "episodes"
    low, high = stratified_bootstrap_ci(units, iqm, reps=reps, confidence=confidence, seed=seed)
    return Estimate(iqm=iqm(x), ci_low=low, ci_high=high, mean=float(x.mean()),
                    median=float(np.median(x)), n_runs=int(x.shape[0]), n_tasks=int(x.shape[1]),
                    n_episodes=int(x.shape[2]), resampled=resampled)
