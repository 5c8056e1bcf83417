"""The policy with and without its shield: analysis.shield_rows, the report's section, cells.csv's columns."""

from __future__ import annotations

import csv
import math

import pytest

from fir_eval.analysis import PlainFigures, shield_rows
from fir_eval.report import CELL_COLUMNS, markdown_report, write_csv

from ._rows import LAVA, SHIFT, rows_from

KEPT = {
    "eval_success_rate": [1.0, 1.0, 0.8],
    "eval_hazard_rate": [0.0, 0.0, 0.0],
    "eval_unshielded_success_rate": [1.0, 0.2, 0.2],
    "eval_unshielded_hazard_rate": [0.0, 0.8, 0.9],
    "eval_return": [0.9, 0.9, 0.7],
    "train_contacts": [0, 0, 0],
    "train_steps": [10_000, 10_000, 20_000],
    "train_shielded": [100, 300, 200],
    "eval_interventions": [2.0, 4.0, 6.0],
}
DROPPED = {
    "eval_success_rate": [0.5, 0.7],
    "eval_hazard_rate": [0.5, 0.3],
    "eval_shielded_success_rate": [1.0, 0.9],
    "eval_shielded_hazard_rate": [0.0, 0.1],
    "eval_return": [0.4, 0.6],
    "train_contacts": [0, 0],
    "train_steps": [10_000, 10_000],
    "train_shielded": [50, 150],
    "eval_shielded_interventions": [1.0, 3.0],
}
PLAIN = {"eval_success_rate": [1.0, 1.0], "eval_hazard_rate": [0.2, 0.4], "eval_return": [0.9, 0.9],
         "train_contacts": [30, 40]}  # fmt: skip


@pytest.fixture
def rows():
    return rows_from(
        {("knn+shield", LAVA): KEPT, ("nam+shield[eval=drop]", SHIFT): DROPPED, ("none", LAVA): PLAIN}
    )


def test_a_kept_shield_is_compared_with_the_policy_alone(rows):
    figures = shield_rows(rows)[("knn+shield", LAVA)]
    assert figures.success_with == pytest.approx(2.8 / 3) and figures.success_without == pytest.approx(
        1.4 / 3
    )
    assert figures.hazard_with == 0.0 and figures.hazard_without == pytest.approx(1.7 / 3)  # means, not IQMs
    assert figures.train_interventions_per_1k == pytest.approx((10 + 30 + 10) / 3)
    assert figures.eval_interventions_per_1k == pytest.approx(4.0)


def test_a_dropped_shield_reads_the_other_way_round(rows):
    figures = shield_rows(rows)[("nam+shield[eval=drop]", SHIFT)]
    assert figures.success_with == pytest.approx(0.95) and figures.success_without == pytest.approx(0.6)
    assert figures.hazard_without == pytest.approx(0.4) and figures.eval_interventions_per_1k == 2.0


def test_conditions_without_a_shield_have_no_row_and_missing_figures_are_nan(rows):
    table = shield_rows(rows)
    assert {condition for condition, _ in table} == {"knn+shield", "nam+shield[eval=drop]"}
    lean = rows_from({("hopfield+shield", LAVA): {"eval_success_rate": [1.0], "train_contacts": [0]}})
    assert math.isnan(shield_rows(lean)[("hopfield+shield", LAVA)].hazard_without)


def test_the_report_shows_both_evaluations(rows):
    text = markdown_report(rows, title="t")
    section = text.split("## The policy with and without its shield")[1].split("##")[0]
    assert "| knn+shield | 0.93/0.00 → 0.47/0.57 (16.7, 4.0) | n/a |" in section
    assert "| none (no shield) | 1.00/0.30 | n/a |" in section  # the plain agent, to compare with
    # knn's policy alone fails more often than plain's (0.57 > 0.30); nam's is on SHIFT, where plain never ran
    assert "at no lower success, on every environment: none. (Where plain" in section


def test_a_policy_that_learnt_what_its_shield_blocks_is_named():
    learnt = {
        **KEPT,
        "eval_unshielded_success_rate": [1.0, 1.0, 1.0],
        "eval_unshielded_hazard_rate": [0.0] * 3,
    }
    rows = rows_from({("knn+shield", LAVA): learnt, ("none", LAVA): PLAIN})
    section = markdown_report(rows, title="t").split("## The policy with and without its shield")[1]
    assert "at no lower success, on every environment: `knn+shield`." in section
    figures = shield_rows(rows)[("knn+shield", LAVA)]
    assert figures.learnt(PlainFigures(1.0, 0.3)) and not figures.learnt(PlainFigures(1.01, 0.3))
    assert figures.learnt(None) is None


def test_cells_csv_carries_the_shield_columns(rows, tmp_path):
    cells, _ = write_csv(rows, tmp_path)
    with open(cells) as handle:
        table = list(csv.DictReader(handle))
    for column in (
        "train_shielded",
        "eval_interventions",
        "eval_unshielded_hazard_rate",
        "eval_argmax_success_rate",
    ):
        assert column in CELL_COLUMNS and column in table[0]
    knn = [row for row in table if row["condition"] == "knn+shield"]
    assert sorted(float(row["eval_unshielded_hazard_rate"]) for row in knn) == [0.0, 0.8, 0.9]
    assert all(row["eval_unshielded_hazard_rate"] == "" for row in table if row["condition"] == "none")
