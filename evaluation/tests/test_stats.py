"""The report's statistics against independently computed values."""

import itertools

import numpy as np
import pytest
from scipy import stats as scipy_stats

from fir_eval.stats import gap_closed, gap_closed_ci, iqm, stratified_bootstrap_ci


@pytest.mark.parametrize(
    "scores",
    [
        [1.0],
        [3.0, 1.0],
        [5.0, 1.0, 3.0],
        [1.0, 2.0, 3.0, 4.0, 100.0],
        list(range(10)),
        [0.2, 0.9, 0.4, 0.4, 0.1, 0.7, 0.3],
    ],
)
def test_iqm_is_the_25_percent_trimmed_mean(scores):
    assert iqm(scores) == pytest.approx(scipy_stats.trim_mean(scores, 0.25))


def test_iqm_of_five_seeds_ignores_the_outlier():
    assert iqm([1, 2, 3, 4, 100]) == 3.0
    assert np.isnan(iqm([]))
    assert iqm([np.nan, 2.0, 4.0]) == 3.0


def exact_bootstrap_distribution(tasks, statistic):
    """Every stratified resample, each with its probability: the bootstrap without Monte Carlo."""
    per_task = [list(itertools.product(task, repeat=len(task))) for task in tasks]
    values = [
        statistic(np.concatenate([np.array(draw) for draw in combo]))
        for combo in itertools.product(*per_task)
    ]
    return np.array(values)


def test_bootstrap_interval_matches_the_exact_bootstrap():
    scores = [0.1, 0.5, 0.9, 0.3]
    exact = exact_bootstrap_distribution([scores], np.mean)
    expected = np.percentile(exact, [2.5, 97.5])
    low, high = stratified_bootstrap_ci([scores], np.mean, reps=20000, seed=1)
    assert low == pytest.approx(expected[0], abs=0.03) and high == pytest.approx(expected[1], abs=0.03)


def test_stratified_bootstrap_resamples_within_each_task():
    easy, hard = [10.0, 11.0, 12.0], [0.0, 1.0]
    exact = exact_bootstrap_distribution([easy, hard], np.mean)
    expected = np.percentile(exact, [2.5, 97.5])
    low, high = stratified_bootstrap_ci([easy, hard], np.mean, reps=20000, seed=2)
    assert low == pytest.approx(expected[0], abs=0.15) and high == pytest.approx(expected[1], abs=0.15)
    # Unstratified resampling could draw five easy runs (mean 12); stratified never exceeds (3*12+2*1)/5.
    assert high <= (3 * 12 + 2 * 1) / 5 + 1e-9


def test_intervals_are_reproducible_and_collapse_on_identical_scores():
    assert stratified_bootstrap_ci([[1.0, 2.0, 3.0]], seed=4) == stratified_bootstrap_ci(
        [[1.0, 2.0, 3.0]], seed=4
    )
    assert stratified_bootstrap_ci([[2.0, 2.0, 2.0]]) == (2.0, 2.0)
    assert all(np.isnan(stratified_bootstrap_ci([[]])))


def test_gap_closed():
    assert gap_closed(100, 20, 60) == 0.5
    assert gap_closed(100, 20, 20) == 1.0
    assert gap_closed(100, 20, 120) == -0.25
    assert np.isnan(gap_closed(50, 50, 10))
    point, low, high = gap_closed_ci([100, 110, 90], [20, 20, 20], [60, 60, 60])
    assert point == pytest.approx(0.5)
    assert low <= point <= high
    assert low >= (90 - 60) / (90 - 20) - 1e-9 and high <= (110 - 60) / (110 - 20) + 1e-9
