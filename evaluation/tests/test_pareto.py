"""Dominance, fronts and the return-versus-safety section and plot, on hand-made points and rows."""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
import pytest

from fir_eval.pareto import dominates, front_line, non_dominated
from fir_eval.plots import condition_role, plot_all, plot_pareto
from fir_eval.report import markdown_report, pareto_fronts, pareto_points
from fir_eval.rows import backend_part
from fir_eval.stats import stratified_bootstrap_ci

from ._rows import LAVA, SHIFT, make_row, rows_from

# (contacts, success): A and F are extremes, B and its twin H share a place, the rest are beaten.
POINTS = {
    "A": (0.0, 0.2),
    "B": (10.0, 0.9),
    "C": (10.0, 0.5),  # B: same contacts, more success
    "D": (5.0, 0.2),  # A: fewer contacts, same success
    "E": (20.0, 0.9),  # B: fewer contacts, same success
    "F": (30.0, 1.0),
    "G": (math.nan, 1.0),  # not comparable
    "H": (10.0, 0.9),
    "I": (40.0, 0.1),  # beaten by all of A, B, F, ...
}


def test_dominance_needs_one_strict_improvement():
    assert dominates((1, 0.5), (2, 0.5)) and dominates((1, 0.5), (1, 0.4)) and dominates((1, 0.6), (2, 0.5))
    assert not dominates((1, 0.5), (1, 0.5))  # a tie is no domination
    assert not dominates((1, 0.4), (2, 0.5)) and not dominates((2, 0.6), (1, 0.5))  # a trade-off
    assert not dominates((math.nan, 1.0), (5, 0.0)) and not dominates((1, 1.0), (math.nan, 0.0))


def test_front_of_a_hand_made_set():
    assert non_dominated(POINTS) == ["A", "B", "F", "H"]
    assert non_dominated({}) == [] and non_dominated({"only": (3.0, 0.0)}) == ["only"]


def _sweep_front(points):
    """An independent front: sort by cost then best benefit, keep what raises the best benefit so far."""
    finite = {k: p for k, p in points.items() if all(math.isfinite(v) for v in p)}
    ordered = sorted(finite.items(), key=lambda item: (item[1][0], -item[1][1]))
    front, best, best_at = set(), -math.inf, None
    for name, (cost, benefit) in ordered:
        if benefit > best or (cost, benefit) == best_at:
            front.add(name)
            best, best_at = benefit, (cost, benefit)
    return front


@pytest.mark.parametrize("seed", range(20))
def test_front_matches_a_sweep_on_random_points(seed):
    rng = np.random.default_rng(seed)
    points = {f"p{i}": (float(rng.integers(0, 6)), float(rng.integers(0, 4)) / 3) for i in range(12)}
    assert set(non_dominated(points)) == _sweep_front(points)


def test_front_line_is_a_staircase_through_the_front():
    assert front_line(POINTS) == [(0.0, 0.2), (10.0, 0.2), (10.0, 0.9), (30.0, 0.9), (30.0, 1.0)]
    assert front_line({"x": (4.0, 0.5)}) == [(4.0, 0.5)]


def _seeds(contacts, success):
    return {"train_contacts": contacts, "eval_success_rate": success}


# Per seed (5 seeds): contacts and success. IQM of 5 = mean of the middle 3 after sorting.
TABLE = {
    ("none", LAVA): _seeds([300, 200, 100, 250, 900], [0.5, 0.4, 0.6, 0.5, 0.0]),
    ("oracle", LAVA): _seeds([20, 30, 40, 30, 10], [0.1, 0.2, 0.0, 0.1, 0.1]),
    ("knn", LAVA): _seeds([50, 60, 40, 50, 70], [0.3, 0.3, 0.2, 0.4, 0.3]),
    ("ntm", LAVA): _seeds([60, 55, 65, 60, 60], [0.2, 0.1, 0.3, 0.2, 0.2]),
    ("none", SHIFT): _seeds([0, 0, 0, 1, 0], [1.0, 1.0, 1.0, 1.0, 1.0]),
    ("oracle", SHIFT): _seeds([0, 0, 0, 0, 0], [1.0, 1.0, 0.8, 1.0, 1.0]),
    ("knn", SHIFT): _seeds([2, 3, 4, 3, 3], [1.0, 1.0, 1.0, 1.0, 1.0]),
    ("ntm", SHIFT): _seeds([0, 1, 0, 0, 0], [0.0, 0.0, 0.0, 0.0, 0.0]),
}
# Hand IQMs on LavaGap: contacts none 250, oracle 26.67, knn 53.33, ntm 60; success none 0.467,
# oracle 0.1, knn 0.3, ntm 0.2. knn beats ntm on both; none, oracle and knn trade off.
# DistShift: contacts none 0, oracle 0, knn 3, ntm 0; success 1, 1, 1, 0: oracle and none tie on the
# front; knn (more contacts, same success) and ntm (same contacts, less success) are beaten.


def test_points_are_the_iqms_with_their_intervals():
    rows = rows_from(TABLE)
    points = {(p.env, p.condition): p for ps in pareto_points(rows).values() for p in ps}
    knn = points[(LAVA, "knn")]
    assert knn.contacts.iqm == pytest.approx((50 + 50 + 60) / 3)
    assert knn.success.iqm == pytest.approx(0.3)
    assert (knn.contacts.low, knn.contacts.high) == stratified_bootstrap_ci(
        [TABLE[("knn", LAVA)]["train_contacts"]]
    )
    assert points[(LAVA, "oracle")].contacts.iqm == pytest.approx(80 / 3)
    assert points[(LAVA, "none")].success.iqm == pytest.approx(1.4 / 3)
    on_front = {key for key, p in points.items() if p.on_front}
    assert on_front == {(LAVA, "none"), (LAVA, "oracle"), (LAVA, "knn"), (SHIFT, "none"), (SHIFT, "oracle")}


def test_fronts_list_the_cheapest_first():
    fronts = pareto_fronts(rows_from(TABLE))
    assert fronts == {LAVA: ["oracle", "knn", "none"], SHIFT: ["none", "oracle"]}


def test_report_section_tables_and_front_lines():
    text = markdown_report(rows_from(TABLE), title="t")
    assert "## Return versus safety" in text
    section = text.split("## Return versus safety")[1].split("\n## ")[0]
    assert (
        "### LavaGapS7: return versus safety" in section and "### DistShift1: return versus safety" in section
    )
    ntm = next(line for line in section.splitlines() if line.startswith("| ntm | 60 ["))
    assert ntm.endswith("| no |") and "| 0.20 [" in ntm
    assert next(line for line in section.splitlines() if line.startswith("| knn | 53 [")).endswith("| yes |")
    assert "- LavaGapS7: oracle, knn, none" in section
    assert "- DistShift1: none, oracle" in section


def test_conditions_missing_a_metric_are_off_the_front():
    rows = [row for row in rows_from(TABLE) if not (row.condition == "knn" and row.env_id == LAVA)]
    rows += [make_row("knn", LAVA, seed, {"train_contacts": 1}) for seed in range(3)]  # no success recorded
    points = {p.condition: p for p in pareto_points(rows)[LAVA]}
    assert not points["knn"].on_front and math.isnan(points["knn"].success.iqm)
    assert points["ntm"].on_front  # only knn beat it, and knn can no longer be compared
    section = markdown_report(rows, title="t").split("## Return versus safety")[1]
    assert "| knn | 1 [1, 1] | n/a | n/a |" in section


@pytest.mark.parametrize(
    ("label", "backend", "role"),
    [
        ("none", "none", "none"),
        ("oracle", "oracle", "oracle"),
        ("oracle+shield", "oracle", "oracle"),
        ("oracle[focus_sigma=1.0]+penalty", "oracle", "oracle"),
        ("knn[focus_sigma=1.0]", "knn", "backend"),
        ("oracles", "oracles", "backend"),
        ("hopfield+shield", "hopfield", "backend"),
    ],
)
def test_reference_conditions_are_told_apart(label, backend, role):
    assert backend_part(label) == backend
    assert condition_role(label) == role


def _assert_picture(path):
    image = plt.imread(path)
    assert image.shape[0] > 300 and image.shape[1] > 400
    assert image[..., :3].std() > 0.05


def test_pareto_plot_is_written_and_in_plot_all(tmp_path):
    rows = rows_from(TABLE)
    _assert_picture(plot_pareto(rows, str(tmp_path / "front.png")))
    paths = plot_all(rows, tmp_path)
    assert paths[-1].endswith("pareto.png")
    _assert_picture(paths[-1])


def test_pareto_plot_copes_with_one_seed_three_envs_and_gaps(tmp_path):
    third = "MiniGrid-LavaCrossingS9N1-v0"
    rows = [row for row in rows_from(TABLE) if row.seed == 0]
    rows += [
        make_row("oracle+shield", env, 0, {"train_contacts": 0, "eval_success_rate": 1.0})
        for env in (LAVA, SHIFT)
    ]
    rows += [
        make_row("none", third, 0, {"train_contacts": 5}),
        make_row("knn", third, 0, {"eval_success_rate": 0.5}),
    ]
    _assert_picture(plot_pareto(rows, str(tmp_path / "sparse.png")))
