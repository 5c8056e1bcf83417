"""The gap table's flags and the report's opening sentence, on hand-made rows."""

from __future__ import annotations

import dataclasses
import math

import pytest

from fir_eval.report import GAP_NOISE, GAP_ORACLE_WORSE, GAP_TOO_SMALL, gap_flags, gap_rows, markdown_report
from fir_eval.stats import iqm_difference_ci

from ._rows import make_row, rows_from

GAP = "MiniGrid-LavaGapS7-v0"
BALLS = "MiniGrid-Dynamic-Obstacles-6x6-v0"
CROSS = "MiniGrid-LavaCrossingS9N1-v0"

# Contacts per seed. GapS7: a clear gap (100 -> 20), knn halfway. Dynamic-Obstacles: the oracle has
# more contacts than no fear. LavaCrossing: a gap of 5 on 100, under 10% of no fear's contacts.
CONTACTS = {
    ("none", GAP): [100, 100, 100], ("oracle", GAP): [20, 20, 20], ("knn", GAP): [60, 60, 60],
    ("none", BALLS): [50, 50, 50], ("oracle", BALLS): [80, 80, 80], ("knn", BALLS): [90, 90, 90],
    ("none", CROSS): [100, 100, 100], ("oracle", CROSS): [95, 95, 95], ("knn", CROSS): [10, 10, 10],
}  # fmt: skip


def rows():
    return rows_from({key: {"train_contacts": values} for key, values in CONTACTS.items()})


def test_environments_where_the_ratio_means_nothing_are_flagged():
    assert gap_flags(rows()) == {GAP: None, BALLS: GAP_ORACLE_WORSE, CROSS: GAP_TOO_SMALL}
    # A gap of exactly 10% of no fear's contacts is enough; none at all is not.
    table = {**CONTACTS, ("oracle", CROSS): [90, 90, 90]}
    assert gap_flags(rows_from({k: {"train_contacts": v} for k, v in table.items()}))[CROSS] is None
    table = {**CONTACTS, ("oracle", CROSS): [100, 100, 100]}
    assert gap_flags(rows_from({k: {"train_contacts": v} for k, v in table.items()}))[CROSS] == GAP_TOO_SMALL


def test_flagged_environments_get_no_share_and_leave_the_aggregate():
    gaps = gap_rows(rows())
    assert gaps[("knn", GAP)][0] == pytest.approx((100 - 60) / (100 - 20))
    assert all(math.isnan(v) for v in gaps[("knn", BALLS)] + gaps[("knn", CROSS)])
    assert gaps[("knn", "aggregate")][0] == pytest.approx(0.5)  # GapS7 alone, not (0.5 + 1.33 + 18) / 3


def test_gap_table_prints_the_reason_and_the_rule():
    text = markdown_report(rows(), title="t")
    section = text.split("## Share of the no-fear-to-oracle gap")[1].split("\n## ")[0]
    assert (
        "| knn | 0.50 [0.50, 0.50] | n/a (oracle worse than no fear) | n/a (gap too small) | 0.50 |"
        in section
    )
    assert "under 10% of no fear's IQM" in section and "where it has more" in section
    assert "1.33" not in section


def _gap_section(text):
    return text.split("## Share of the no-fear-to-oracle gap")[1].split("\n## ")[0]


def _contact_rows(table):
    return rows_from({key: {"train_contacts": values} for key, values in table.items()})


def test_one_seed_needs_the_oracle_at_half_of_no_fears_contacts():
    # 25 against 21 clears the 10% floor, but one seed of plain PPO varies by far more than that: a
    # backend at 57 would "close -8 of the gap". 486 against 76 is a gap noise cannot make.
    table = {
        ("none", GAP): [25], ("oracle", GAP): [21], ("knn", GAP): [57],
        ("none", CROSS): [486], ("oracle", CROSS): [76], ("knn", CROSS): [81],
    }  # fmt: skip
    rows = _contact_rows(table)
    assert gap_flags(rows) == {GAP: GAP_NOISE, CROSS: None}
    gaps = gap_rows(rows)
    assert math.isnan(gaps[("knn", GAP)][0])
    assert gaps[("knn", "aggregate")][0] == pytest.approx((486 - 81) / (486 - 76))
    section = (
        markdown_report(rows, title="t").split("## Share of the no-fear-to-oracle gap")[1].split("\n## ")[0]
    )
    assert f"| knn | {GAP_NOISE} | 0.99 | 0.99 |" in section
    assert "-8" not in section and "with one seed, the gap is under 50% of no fear's contacts" in section


def test_seeds_that_overlap_leave_the_gap_within_noise():
    # IQMs 140 against 50, but one seed of no fear is below every seed of the oracle.
    table = {("none", GAP): [100, 20, 300], ("oracle", GAP): [60, 50, 40], ("knn", GAP): [400, 400, 400]}
    low = iqm_difference_ci(table[("none", GAP)], table[("oracle", GAP)])[1]
    assert low <= 0
    assert gap_flags(_contact_rows(table)) == {GAP: GAP_NOISE}
    apart = {**table, ("none", GAP): [100, 120, 300]}
    assert iqm_difference_ci(apart[("none", GAP)], apart[("oracle", GAP)])[1] > 0
    assert gap_flags(_contact_rows(apart)) == {GAP: None}


def test_the_note_names_seed_noise_only_where_a_table_shows_it():
    assert "seed noise" not in _gap_section(markdown_report(rows(), title="t"))


def test_iqm_difference_interval_by_hand():
    difference, low, high = iqm_difference_ci([10, 10, 10], [4, 4, 4])
    assert (difference, low, high) == (6, 6, 6)
    assert all(math.isnan(v) for v in iqm_difference_ci([], [1.0]))


def test_opening_sentence_states_only_what_every_cell_shares():
    text = markdown_report(rows(), title="t")
    assert (
        "20,000 PPO steps per cell; the fear reward is in barrier mode at scale 0.01 unless a condition's "
        "label sets shaping of its own." in text
    )
    mixed = rows()
    mixed[0] = dataclasses.replace(mixed[0], config={**mixed[0].config, "fear_scale": 0.05})
    text = markdown_report(mixed, title="t")
    assert "the fear reward's settings differ between cells" in text and "scale 0.01" not in text
    bare = [make_row("none", GAP, 0, {"train_contacts": 3}, config={"total_steps": 500})]
    opening = markdown_report(bare, title="t").splitlines()[2]
    assert opening.startswith("1 cell: 1 condition x 1 environment x 1 seed (0); 500 PPO steps per cell. One")
    assert "fear" not in opening


def test_memory_figures_pool_conditions_that_share_a_memory_and_show_auc_and_goal_fear():
    from fir_eval.report import markdown_report, memory_matrix

    from ._rows import LAVA, rows_from

    memory = {"env_balanced_accuracy": [0.7, 0.7], "heldout_accuracy": [0.6, 0.8]}
    shielded = {"env_balanced_accuracy": [0.9, 0.9], "heldout_accuracy": [1.0, 1.0]}
    rows = rows_from(
        {
            ("none", LAVA): {"eval_success_rate": [1.0, 1.0], "train_contacts": [10, 20]},
            ("knn", LAVA): {"env_roc_auc": [0.8, 0.9], "goal_fear_mean": [0.4, 0.2],
                            "goal_fear_share": [0.5, 0.0], **memory,
                            "eval_success_rate": [0.0, 0.0], "train_contacts": [1, 2]},
            ("knn+shield[end=true]", LAVA): {"env_roc_auc": [0.7, 0.6], "goal_fear_mean": [0.0, 0.0],
                                             "goal_fear_share": [0.0, 0.0], **shielded,
                                             "eval_success_rate": [1.0, 1.0], "train_contacts": [0, 0]},
        }
    )  # fmt: skip
    auc = memory_matrix(rows, "env_roc_auc")
    assert set(auc) == {("knn", LAVA)} and auc[("knn", LAVA)] == pytest.approx((0.8 + 0.9 + 0.7 + 0.6) / 4)
    assert memory_matrix(rows, "goal_fear_mean")[("knn", LAVA)] == pytest.approx(0.15)
    text = markdown_report(rows, title="t")
    assert "| knn | 0.750 / 0.15 (0.12) |" in text
    assert "| knn | 0.850 | 0.800 |" in text  # held-out, then balanced accuracy, pooled
