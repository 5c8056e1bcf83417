"""Reports and plots from fixed synthetic rows."""

import csv
import dataclasses

import matplotlib.pyplot as plt
import numpy as np
import pytest

from fir_eval.config import EvalConfig
from fir_eval.plots import plot_all
from fir_eval.report import accuracy_matrix, gap_rows, markdown_report, summarise, write_csv
from fir_eval.stats import iqm
from fir_eval.store import Row

ENVS = ("MiniGrid-LavaGapS7-v0", "MiniGrid-DistShift1-v0")
CONTACTS = {"none": [100, 120, 80, 90, 400], "oracle": [20, 10, 30, 20, 20], "knn": [60, 70, 50, 60, 60]}


def make_rows() -> list[Row]:
    rows = []
    config = EvalConfig().to_dict()
    for condition, contacts in CONTACTS.items():
        for e, env in enumerate(ENVS):
            for seed, count in enumerate(contacts):
                metrics = {
                    "eval_return": 0.1 * seed + 0.5 * e,
                    "eval_success_rate": 1.0 if seed % 2 else 0.0,
                    "train_contacts": count * (e + 1),
                    "first_success_step": None if condition == "none" else 1000 * (seed + 1),
                    "train_contacts_per_1k": count / 20,
                }
                if condition != "none":
                    metrics.update(env_balanced_accuracy=0.6 + 0.1 * e + 0.01 * seed, heldout_accuracy=0.9)
                curves = [{"step": s, "return": 0.01 * s * (seed + 1), "contacts_lava": s, "contacts_ball": 0,
                           "contacts_wall": 0, "episodes": s} for s in (1000, 2000, 3000)]  # fmt: skip
                backend = None if condition == "none" else condition
                rows.append(Row(f"{condition}{env}{seed}", "exp", "paper", condition, backend, env, seed,
                                config, {}, metrics, curves, None, {"fir-memory": "0.1.0"}, 1.0, "w", "run",
                                float(len(rows))))  # fmt: skip
    return rows


def test_summaries_are_iqms_over_seeds():
    summaries = {(s.condition, s.env, s.metric): s for s in summarise(make_rows())}
    lava = summaries[("none", ENVS[0], "train_contacts")]
    assert lava.iqm == iqm(CONTACTS["none"]) == pytest.approx((90 + 100 + 120) / 3)
    assert lava.seeds == 5 and lava.low <= lava.iqm <= lava.high
    pooled = summaries[("none", "aggregate", "train_contacts")]
    assert pooled.iqm == pytest.approx(iqm(CONTACTS["none"] + [2 * c for c in CONTACTS["none"]]))


def test_gap_closed_uses_the_iqms():
    gaps = gap_rows(make_rows())
    none, oracle, knn = (iqm(CONTACTS[c]) for c in ("none", "oracle", "knn"))
    assert gaps[("knn", ENVS[0])][0] == pytest.approx((none - knn) / (none - oracle))
    assert gaps[("knn", "aggregate")][0] == pytest.approx((none - knn) / (none - oracle))


def test_accuracy_matrix_averages_seeds():
    matrix = accuracy_matrix(make_rows())
    assert matrix[("knn", ENVS[1])] == pytest.approx(0.7 + 0.02)
    assert matrix[("oracle", "Empty (held-out)")] == pytest.approx(0.9)
    assert ("none", ENVS[0]) not in matrix


def test_markdown_report_shows_each_table():
    text = markdown_report(make_rows(), title="test report")
    assert text.startswith("# test report")
    for heading in ("Final evaluation return", "Evaluation success rate", "Hazard contacts during training",
                    "Share of the no-fear-to-oracle gap", "Memory accuracy", "Other figures"):  # fmt: skip
        assert f"## {heading}" in text
    knn_contacts = next(line for line in text.splitlines() if line.startswith("| knn | 60 ["))
    assert knn_contacts.count("|") == 5
    assert "| none | never (0/10) |" in text


def test_csv_files_hold_every_cell_and_summary(tmp_path):
    cells, summary = write_csv(make_rows(), tmp_path)
    with open(cells) as handle:
        assert len(list(csv.DictReader(handle))) == 30
    with open(summary) as handle:
        rows = list(csv.DictReader(handle))
    assert {row["metric"] for row in rows} == {"eval_return", "eval_success_rate", "train_contacts"}
    assert len(rows) == 3 * 3 * 3  # metrics x conditions x (2 envs + aggregate)


def test_plots_are_written(tmp_path):
    paths = plot_all(make_rows(), tmp_path)
    names = [p.split("/")[-1] for p in paths]
    assert names == ["learning_curves.png", "hazard_curves.png", "accuracy.png", "pareto.png"]
    for path in paths:
        image = plt.imread(path)
        assert image.shape[0] > 200 and image.shape[1] > 300
        assert image[..., :3].std() > 0.05  # not a blank canvas


def test_one_seed_per_environment_gives_no_interval():
    rows = [row for row in make_rows() if row.seed == 0]
    summaries = {(s.condition, s.env, s.metric): s for s in summarise(rows)}
    aggregate = summaries[("none", "aggregate", "train_contacts")]
    assert aggregate.iqm == pytest.approx(iqm([100, 200]))
    assert np.isnan(aggregate.low) and np.isnan(aggregate.high)
    assert "| none | 100 | 200 | 150 |" in markdown_report(rows, title="one seed")


def test_versions_line_lists_every_package_any_cell_used():
    rows = make_rows()
    rows[0] = dataclasses.replace(rows[0], versions={"fir-memory": "0.1.0", "fir-memory-knn": "0.1.0"})
    rows[1] = dataclasses.replace(rows[1], versions={"fir-memory": "0.2.0", "fir-memory-ntm": "0.1.0"})
    versions = markdown_report(rows, title="t").splitlines()[-1]
    assert versions == "Versions: fir-memory 0.1.0 / 0.2.0, fir-memory-knn 0.1.0, fir-memory-ntm 0.1.0"
