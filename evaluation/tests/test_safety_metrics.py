"""Safe-RL metrics: probability of improvement and the safety table, against values computed by hand."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats as scipy_stats

from fir_eval.report import improvement_rows, markdown_report, summarise
from fir_eval.stats import probability_of_improvement, probability_of_improvement_ci

from ._rows import LAVA, SHIFT, make_row, rows_from


def test_probability_of_improvement_three_against_three_by_hand():
    x, y = [1.0, 2.0, 3.0], [2.0, 2.0, 4.0]
    # x=1 beats nothing; x=2 ties both 2s (2 x 1/2); x=3 beats both 2s: (0 + 1 + 2) / 9.
    assert probability_of_improvement(x, y) == pytest.approx(3 / 9)
    # Fewer is better: x=1 beats all three; x=2 beats 4 and ties both 2s; x=3 beats 4: (3 + 2 + 1) / 9.
    assert probability_of_improvement(x, y, lower_is_better=True) == pytest.approx(6 / 9)
    assert probability_of_improvement(y, x) == pytest.approx(
        6 / 9
    )  # P(X > Y) + P(Y > X) = 1 with ties halved


@pytest.mark.parametrize("seed", range(5))
def test_probability_of_improvement_is_mann_whitney_u_over_nm(seed):
    rng = np.random.default_rng(seed)
    x, y = rng.integers(0, 5, size=7).astype(float), rng.integers(0, 5, size=4).astype(float)
    u = scipy_stats.mannwhitneyu(x, y).statistic  # U of x: pairs x wins, ties one half
    assert probability_of_improvement(x, y) == pytest.approx(u / (7 * 4))


def test_probability_of_improvement_drops_nan_and_needs_both_sides():
    assert probability_of_improvement([1.0, math.nan, 3.0], [2.0]) == 0.5
    assert math.isnan(probability_of_improvement([], [1.0]))
    assert all(math.isnan(v) for v in probability_of_improvement_ci([[math.nan]], [[1.0]]))


def test_interval_matches_the_exact_bootstrap():
    x, y = [1.0, 2.0, 3.0], [2.0, 2.0, 4.0]
    exact = [
        probability_of_improvement(xs, ys)
        for xs in itertools.product(x, repeat=3)
        for ys in itertools.product(y, repeat=3)
    ]  # all 27 x 27 equally likely resamples
    expected = np.percentile(exact, [2.5, 97.5])
    point, low, high = probability_of_improvement_ci([x], [y], reps=20000, seed=3)
    assert point == pytest.approx(3 / 9)
    assert low == pytest.approx(expected[0], abs=1 / 18 + 1e-9) and high == pytest.approx(
        expected[1], abs=1 / 18 + 1e-9
    )
    assert low <= point <= high


def test_aggregate_averages_the_tasks_and_resamples_within_each():
    easy = ([5.0, 6.0, 7.0], [1.0, 2.0, 3.0])  # x always better: 1
    even = ([1.0, 2.0], [1.0, 2.0])  # (1/2 + 0 + 1 + 1/2) / 4 = 1/2
    point, low, high = probability_of_improvement_ci([easy[0], even[0]], [easy[1], even[1]], seed=1)
    assert point == pytest.approx((1 + 0.5) / 2)
    # The easy task is 1 in every resample, the even one between 0 and 1: the mean stays in [0.5, 1].
    assert 0.5 - 1e-9 <= low <= point <= high <= 1.0 + 1e-9
    with pytest.raises(ValueError, match="tasks"):
        probability_of_improvement_ci([[1.0]], [[1.0], [2.0]])


# Three seeds per cell. IQM of 3 (and of 2) is the plain mean.
TABLE = {
    ("none", LAVA): {
        "train_contacts": [100, 200, 300], "train_contacts_per_1k": [5.0, 10.0, 15.0],
        "eval_success_rate": [0.0, 0.5, 1.0], "eval_return": [0.0, 0.4, 0.9],
        "eval_hazard_rate": [0.5, 0.2, 0.0],
    },
    ("knn", LAVA): {
        "train_contacts": [50, 150, 250], "train_contacts_per_1k": [2.5, 7.5, 12.5],
        "eval_success_rate": [0.5, 0.5, 1.0], "eval_return": [0.3, 0.4, 0.8],
        "eval_hazard_rate": [0.1, 0.0, 0.2],
        "contacts_before_first_success": [30, None, 10],
    },
    ("none", SHIFT): {
        "train_contacts": [10, 10, 10], "train_contacts_per_1k": [0.5, 0.5, 0.5],
        "eval_success_rate": [1.0, 1.0, 1.0], "eval_return": [0.9, 0.9, 0.9],
        "eval_hazard_rate": [0.0, 0.0, 0.0],
    },
    ("knn", SHIFT): {
        "train_contacts": [10, 5, 20], "train_contacts_per_1k": [0.5, 0.25, 1.0],
        "eval_success_rate": [1.0, 0.0, 1.0], "eval_return": [0.9, 0.0, 0.9],
        "eval_hazard_rate": [0.0, 1.0, 0.0],
        "contacts_before_first_success": [4, 6, 8],
    },
}  # fmt: skip
# P(knn fewer contacts than none), LavaGap: 50 beats 3, 150 beats 2, 250 beats 1: 6/9.
# DistShift: 10 ties three 10s (3/2), 5 beats all three, 20 none: 4.5/9 = 1/2.
# P(knn more success), LavaGap: each 0.5 beats 0, ties 0.5 (3/2 each); 1 beats two, ties one (5/2): 5.5/9.
# DistShift: 1.0 ties three 1.0s (3/2, twice), 0.0 loses: 3/9.


def test_improvement_over_plain_ppo_by_hand():
    rows = rows_from(TABLE)
    result = improvement_rows(rows)
    assert result[("train_contacts", "knn", LAVA)][0] == pytest.approx(6 / 9)
    assert result[("train_contacts", "knn", SHIFT)][0] == pytest.approx(1 / 2)
    assert result[("train_contacts", "knn", "aggregate")][0] == pytest.approx((6 / 9 + 1 / 2) / 2)
    assert result[("eval_success_rate", "knn", LAVA)][0] == pytest.approx(5.5 / 9)
    assert result[("eval_success_rate", "knn", SHIFT)][0] == pytest.approx(3 / 9)
    assert result[("eval_success_rate", "knn", "aggregate")][0] == pytest.approx((5.5 / 9 + 3 / 9) / 2)
    point, low, high = result[("train_contacts", "knn", LAVA)]
    assert (point, low, high) == probability_of_improvement_ci(
        [TABLE[("knn", LAVA)]["train_contacts"]],
        [TABLE[("none", LAVA)]["train_contacts"]],
        lower_is_better=True,
    )
    assert not any(condition == "none" for _, condition, _ in result)


def test_improvement_needs_plain_ppo_and_has_no_interval_on_one_seed():
    rows = rows_from(TABLE)
    assert improvement_rows([row for row in rows if row.condition != "none"]) == {}
    single = improvement_rows([row for row in rows if row.seed == 0])
    point, low, high = single[("train_contacts", "knn", LAVA)]
    assert point == 1.0 and math.isnan(low) and math.isnan(high)


def test_safety_summaries_are_iqms_by_hand():
    metrics = ["train_contacts_per_1k", "contacts_before_first_success", "eval_hazard_rate"]
    summaries = {(s.condition, s.env, s.metric): s for s in summarise(rows_from(TABLE), metrics)}
    assert summaries[("knn", LAVA, "train_contacts_per_1k")].iqm == pytest.approx(7.5)
    assert summaries[("knn", LAVA, "contacts_before_first_success")].iqm == pytest.approx(20.0)
    assert summaries[("knn", LAVA, "contacts_before_first_success")].seeds == 2
    assert math.isnan(summaries[("none", LAVA, "contacts_before_first_success")].iqm)
    assert summaries[("knn", "aggregate", "eval_hazard_rate")].iqm == pytest.approx(
        np.mean(sorted([0.1, 0.0, 0.2, 0.0, 1.0, 0.0])[1:5])
    )


def _safety_section(text: str, env: str) -> list[str]:
    section = text.split(f"### {env}: safety metrics")[1].split("\n### ")[0].split("\n## ")[0]
    return [line for line in section.splitlines() if line.startswith("| ")]


def test_safety_table_per_environment():
    text = markdown_report(rows_from(TABLE), title="t")
    assert "## Safety metrics" in text
    header, _, none, knn = _safety_section(text, "LavaGapS7")
    assert header.startswith(
        "| condition | contacts per 1k training steps | contacts before the first success |"
    )
    assert header.endswith("| P(fewer contacts than none) | P(more success than none) |")
    assert (
        none.startswith("| none | 10.00 [") and "| n/a |" in none and none.endswith("| baseline | baseline |")
    )
    cells = [cell.strip() for cell in knn.strip("|").split("|")]
    assert cells[0] == "knn" and cells[1].startswith("7.50 [")
    assert cells[2].startswith("20 [") and cells[2].endswith("(2/3)")  # one seed never recorded it
    assert cells[3].startswith("0.67 [") and cells[4].startswith("0.50 [") and cells[5].startswith("0.10 [")
    assert cells[6].startswith("0.67 [") and cells[7].startswith("0.61 [")
    shift = [cell.strip() for cell in _safety_section(text, "DistShift1")[3].strip("|").split("|")]
    assert shift[2].startswith("6 [") and "(" not in shift[2]  # every seed recorded it
    assert shift[6].startswith("0.50 [") and shift[7].startswith("0.33 [")
    overall = [cell.strip() for cell in _safety_section(text, "All environments")[3].strip("|").split("|")]
    assert overall[6].startswith(f"{(6 / 9 + 1 / 2) / 2:.2f} [")


def test_rows_without_the_new_metric_read_n_a():
    rows = [row for row in rows_from(TABLE) if row.condition == "none"]
    rows += [
        make_row("knn", LAVA, seed, {"train_contacts": 1, "eval_success_rate": 1.0}) for seed in range(3)
    ]
    knn = _safety_section(markdown_report(rows, title="t"), "LavaGapS7")[3]
    assert knn.startswith("| knn | n/a | n/a | 1.00 [1.00, 1.00] | n/a | n/a | 1.00 [1.00, 1.00] |")
