"""Statistics over seeds: interquartile mean, stratified bootstrap intervals, probability of improvement.

Following Agarwal et al. (2021), "Deep RL at the edge of the statistical precipice":
the interquartile mean (IQM) is the mean of the middle 50% of scores, robust to an
outlying seed yet less noisy than the median; confidence intervals come from a
percentile bootstrap that resamples seeds independently within each task
(environment), so every task keeps its number of runs. The probability of
improvement P(X > Y) is the chance that a random run of one condition beats a
random run of another on the same task (the Mann-Whitney U statistic over n m),
averaged over tasks.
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
    if statistic is iqm:
        values = _iqm_rows(pooled)  # the same numbers, without a Python call per resample
    else:
        values = np.array([statistic(row) for row in pooled])
    tail = (1.0 - level) / 2.0 * 100.0
    low, high = np.percentile(values, [tail, 100.0 - tail])
    return float(low), float(high)


def _iqm_rows(matrix: np.ndarray) -> np.ndarray:
    """The IQM of every row of a (rows, n) matrix without NaN."""
    ordered = np.sort(matrix, axis=1)
    cut = int(0.25 * ordered.shape[1])
    return ordered[:, cut : ordered.shape[1] - cut].mean(axis=1)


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


def iqm_difference_ci(
    x: Sequence[float] | np.ndarray,
    y: Sequence[float] | np.ndarray,
    *,
    level: float = 0.95,
    reps: int = BOOTSTRAP_REPS,
    seed: int = 0,
) -> tuple[float, float, float]:
    """IQM of ``x`` minus IQM of ``y``, with a percentile bootstrap interval.

    Each resample draws the runs of ``x`` and those of ``y`` independently with
    replacement, each keeping its number of runs; NaN runs are dropped.

    Args:
        x: per-seed scores of one condition.
        y: per-seed scores of the other.
        level: coverage of the interval.
        reps: number of resamples.
        seed: seed of the resampling.

    Returns:
        (difference, low, high); all NaN when either side has no scores.
    """
    a, b = _clean(x), _clean(y)
    if a.size == 0 or b.size == 0:
        return float("nan"), float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    xs = a[rng.integers(0, a.size, size=(reps, a.size))]
    ys = b[rng.integers(0, b.size, size=(reps, b.size))]
    samples = _iqm_rows(xs) - _iqm_rows(ys)
    tail = (1.0 - level) / 2.0 * 100.0
    low, high = np.percentile(samples, [tail, 100.0 - tail])
    return iqm(a) - iqm(b), float(low), float(high)


def _clean(scores: Sequence[float] | np.ndarray) -> np.ndarray:
    values = np.asarray(scores, dtype=np.float64).ravel()
    return values[~np.isnan(values)]


def probability_of_improvement(
    x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray, *, lower_is_better: bool = False
) -> float:
    """P(X > Y): the share of all (x, y) pairs of runs where x beats y, a tie counting one half.

    This is the Mann-Whitney U statistic of ``x`` against ``y`` over ``n m``; NaN runs are dropped.

    Args:
        x: per-seed scores of the condition that may improve.
        y: per-seed scores of the one it is compared with.
        lower_is_better: compare P(X < Y) instead (for costs such as hazard contacts).

    Returns:
        The probability, or NaN when either side has no scores.
    """
    a, b = _clean(x), _clean(y)
    if a.size == 0 or b.size == 0:
        return float("nan")
    return float(_pairwise_wins(a[None, :], b[None, :], lower_is_better)[0])


def _pairwise_wins(x: np.ndarray, y: np.ndarray, lower_is_better: bool) -> np.ndarray:
    """P(X > Y) for each row of (rows, n) ``x`` against the same row of (rows, m) ``y``."""
    left, right = x[:, :, None], y[:, None, :]
    if lower_is_better:
        left, right = right, left
    return (left > right).mean(axis=(1, 2)) + 0.5 * (left == right).mean(axis=(1, 2))


def probability_of_improvement_ci(
    x_by_task: Sequence[Sequence[float] | np.ndarray],
    y_by_task: Sequence[Sequence[float] | np.ndarray],
    *,
    lower_is_better: bool = False,
    level: float = 0.95,
    reps: int = BOOTSTRAP_REPS,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Probability of improvement averaged over tasks, with a stratified bootstrap interval.

    Each resample draws, for every task, the runs of ``x`` and those of ``y`` independently
    with replacement (each keeps its number of runs), and averages P(X > Y) over the tasks.
    A task where either side has no scores is left out.

    Args:
        x_by_task: per-seed scores of the improving condition, one array per task.
        y_by_task: per-seed scores of the baseline, one array per task, in the same order.
        lower_is_better: compare P(X < Y) instead.
        level: coverage of the interval.
        reps: number of resamples.
        seed: seed of the resampling.

    Returns:
        (point estimate, low, high); all NaN when no task has scores on both sides.
    """
    if len(x_by_task) != len(y_by_task):
        raise ValueError(f"{len(x_by_task)} tasks of x but {len(y_by_task)} of y")
    pairs = [(_clean(x), _clean(y)) for x, y in zip(x_by_task, y_by_task, strict=True)]
    pairs = [(x, y) for x, y in pairs if x.size and y.size]
    if not pairs:
        return float("nan"), float("nan"), float("nan")
    point = float(
        np.mean([probability_of_improvement(x, y, lower_is_better=lower_is_better) for x, y in pairs])
    )
    rng = np.random.default_rng(seed)
    samples = np.zeros(reps)
    for x, y in pairs:
        xs = x[rng.integers(0, x.size, size=(reps, x.size))]
        ys = y[rng.integers(0, y.size, size=(reps, y.size))]
        samples += _pairwise_wins(xs, ys, lower_is_better)
    samples /= len(pairs)
    tail = (1.0 - level) / 2.0 * 100.0
    low, high = np.percentile(samples, [tail, 100.0 - tail])
    return point, float(low), float(high)
