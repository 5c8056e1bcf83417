"""Statistics over seeds: interquartile mean and stratified bootstrap confidence intervals.

Following Agarwal et al. (2021), "Deep RL at the edge of the statistical precipice":
the interquartile mean (IQM) is the mean of the middle 50% of scores, robust to an
outlying seed yet less noisy than the median; confidence intervals come from a
percentile bootstrap that resamples seeds independently within each task
(environment), so every task keeps its number of runs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

BOOTSTRAP_REPS = 2000
"""Bootstrap resamples behind every interval."""


def iqm(scores: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean: drop the lowest and highest floor(n/4) scores, average the rest.

    This is ``scipy.stats.trim_mean(scores, 0.25)``; NaN scores are ignored.

    Returns:
        The IQM, or NaN when there are no scores.
    """
    values = np.sort(np.asarray(scores, dtype=np.float64).ravel())
    values = values[~np.isnan(values)]
    if values.size == 0:
        return float("nan")
    cut = int(0.25 * values.size)
    return float(values[cut : values.size - cut].mean())


def stratified_bootstrap_ci(
    scores_by_task: Sequence[Sequence[float] | np.ndarray],
    statistic: Callable[[np.ndarray], float] = iqm,
    *,
    level: float = 0.95,
    reps: int = BOOTSTRAP_REPS,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic`` over the pooled scores of all tasks.

    Each resample draws, for every task separately, as many runs as it has, with
    replacement, then applies ``statistic`` to all drawn scores together.

    Args:
        scores_by_task: one array of per-seed scores for each task (NaN are dropped).
        statistic: what to compute on the pooled scores (default: IQM).
        level: coverage of the interval.
        reps: number of resamples.
        seed: seed of the resampling, so reports are reproducible.

    Returns:
        (low, high); (NaN, NaN) when there are no scores.
    """
    tasks = [np.asarray(task, dtype=np.float64).ravel() for task in scores_by_task]
    tasks = [task[~np.isnan(task)] for task in tasks]
    tasks = [task for task in tasks if task.size]
    if not tasks:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    draws = [task[rng.integers(0, task.size, size=(reps, task.size))] for task in tasks]
    pooled = np.concatenate(draws, axis=1)
    values = np.array([statistic(row) for row in pooled])
    tail = (1.0 - level) / 2.0 * 100.0
    low, high = np.percentile(values, [tail, 100.0 - tail])
    return float(low), float(high)


def gap_closed(none: float, oracle: float, backend: float, *, min_gap: float = 1e-9) -> float:
    """Share of the gap between no fear and the oracle that a backend closes.

    ``(none - backend) / (none - oracle)``: 0 is no better than plain PPO, 1 as good
    as the oracle, above 1 better than it, below 0 worse than no fear.

    Returns:
        The share, or NaN when the gap is smaller than ``min_gap``.
    """
    gap = none - oracle
    if not np.isfinite(gap) or abs(gap) < min_gap or not np.isfinite(backend):
        return float("nan")
    return float((none - backend) / gap)


def gap_closed_ci(
    none: Sequence[float],
    oracle: Sequence[float],
    backend: Sequence[float],
    *,
    level: float = 0.95,
    reps: int = BOOTSTRAP_REPS,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Gap closed on the IQMs of three sets of seeds, with a bootstrap interval.

    Each resample draws the seeds of each condition independently with replacement.

    Returns:
        (point estimate, low, high).
    """
    groups = [np.asarray(g, dtype=np.float64) for g in (none, oracle, backend)]
    groups = [g[~np.isnan(g)] for g in groups]
    if any(g.size == 0 for g in groups):
        return float("nan"), float("nan"), float("nan")
    point = gap_closed(*(iqm(g) for g in groups))
    rng = np.random.default_rng(seed)
    samples = []
    for _ in range(reps):
        resampled = [iqm(g[rng.integers(0, g.size, g.size)]) for g in groups]
        samples.append(gap_closed(*resampled))
    samples = np.asarray(samples)
    samples = samples[np.isfinite(samples)]
    if samples.size == 0:
        return point, float("nan"), float("nan")
    tail = (1.0 - level) / 2.0 * 100.0
    low, high = np.percentile(samples, [tail, 100.0 - tail])
    return point, float(low), float(high)
