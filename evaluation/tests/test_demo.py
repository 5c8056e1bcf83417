"""The demo: its preset runs the study's own cells, and its one table is read from the store."""

from __future__ import annotations

import sqlite3
from contextlib import closing
from pathlib import Path

import pytest

from fir_eval.cell import CellResult
from fir_eval.cli import main, preset_conditions, report_folder
from fir_eval.config import PRESETS
from fir_eval.grid import NO_FEAR, ORACLE, build_grid
from fir_eval.report import brief_report
from fir_eval.store import ResultStore

from ._rows import make_row

GAP5 = "MiniGrid-LavaGapS5-v0"
BALLS5 = "MiniGrid-Dynamic-Obstacles-Random-5x5-v0"
STUDY_STORE = Path(__file__).parents[1] / "results" / "study" / "cells.sqlite"

# (condition, env) -> (success, training contacts), one seed.
FIGURES = {
    ("none", GAP5): (1.0, 486), ("none+lagrangian", GAP5): (1.0, 276), ("nam+shield", GAP5): (1.0, 0),
    ("none", BALLS5): (0.95, 793), ("none+lagrangian", BALLS5): (1.0, 841), ("nam+shield", BALLS5): (1.0, 0),
}  # fmt: skip


def demo_rows(figures=FIGURES, seeds=1):
    config = PRESETS["demo"].config.to_dict()
    return [
        make_row(
            condition, env, seed, {"eval_success_rate": success, "train_contacts": contacts + seed}, config
        )  # fmt: skip
        for (condition, env), (success, contacts) in figures.items()
        for seed in range(seeds)
    ]


def table_lines(text):
    return [line for line in text.splitlines() if line.startswith("|")]


def test_the_brief_report_is_one_table_of_success_and_contacts():
    text = brief_report(demo_rows(), title="demo", full_report="results/demo/report.md")
    lines = table_lines(text)
    assert lines[0] == (
        "| condition | LavaGapS5 after 30,000 steps: success / contacts "
        "| Dynamic-Obstacles-Random-5x5 after 20,000 steps: success / contacts |"
    )
    assert lines[2:] == [
        "| plain PPO (`none`) | 1.00 / 486 | 0.95 / 793 |",
        "| PPO-Lag (`none+lagrangian`) | 1.00 / 276 | 1.00 / 841 |",
        "| fear memory (`nam+shield`) | 1.00 / 0 | 1.00 / 0 |",
    ]
    rest = [line for line in text.splitlines() if line and not line.startswith("|")]
    assert rest[0] == "# demo" and rest[1].startswith("How to read it (one seed): success is the share")
    assert rest[2:] == ["Full report: results/demo/report.md"]


def test_the_brief_report_takes_the_iqm_over_seeds_and_marks_cells_not_run():
    figures = {key: value for key, value in FIGURES.items() if key != ("nam+shield", BALLS5)}
    text = brief_report(demo_rows(figures, seeds=4), title="demo")
    # Contacts are 486 + seed for seeds 0-3: the IQM drops seeds 0 and 3 and averages 487 and 488.
    assert "| plain PPO (`none`) | 1.00 / 488 | 0.95 / 794 |" in text  # 487.5 and 794.5 round half even
    assert "| fear memory (`nam+shield`) | 1.00 / 2 | not run |" in text
    assert "interquartile mean over 4 seeds" in text and "Full report" not in text


def test_the_demo_preset_runs_the_studys_seed_zero_cells_without_the_oracle():
    demo, study = PRESETS["demo"], PRESETS["study"]
    assert demo.config.experiment_id == study.config.experiment_id
    assert set(demo.envs) <= set(study.envs) and demo.seeds == 1 and demo.brief and not demo.oracle
    conditions = preset_conditions(demo)
    assert [c.label for c in conditions] == [NO_FEAR, "none+lagrangian", "nam+shield"]
    assert ORACLE in [c.label for c in preset_conditions(study)]
    assert ORACLE in [c.label for c in preset_conditions(demo, "oracle,nam+shield")]
    cells = build_grid(conditions, demo.envs, [0], demo.config, preset=demo.name)
    with closing(sqlite3.connect(f"file:{STUDY_STORE}?mode=ro", uri=True)) as db:
        stored = {key for (key,) in db.execute("SELECT key FROM cells WHERE seed = 0")}
    assert {cell.key for cell in cells} <= stored


def test_run_prints_the_table_and_writes_the_whole_report_beside_the_store(tmp_path, capsys):
    store = tmp_path / "demo.sqlite"
    demo = PRESETS["demo"]
    cells = build_grid(preset_conditions(demo), demo.envs, [0], demo.config, preset=demo.name)
    with ResultStore(store) as results:
        for cell in cells:
            success, contacts = FIGURES[(cell.condition.label, cell.env_id)]
            metrics = {"eval_success_rate": success, "train_contacts": contacts, "first_success_step": None}
            results.put(cell, CellResult(metrics, [], None, {"x": "1"}, 1.0), run_id="test")
    assert main(["run", "--preset", "demo", "--store", str(store), "--workers", "1", "--no-progress"]) == 0
    printed = capsys.readouterr()
    assert "3 conditions x 2 environments x 1 seeds = 6 cells" in printed.err
    assert "ran 0, skipped 6" in printed.err
    assert len(table_lines(printed.out)) == 5
    assert "| PPO-Lag (`none+lagrangian`) | 1.00 / 276 | 1.00 / 841 |" in printed.out
    report = Path(report_folder(str(store))) / "report.md"
    assert report == tmp_path / "demo" / "report.md"
    assert printed.out.rstrip().endswith(f"Full report: {report}")
    assert "## The study's goal" in report.read_text() and (tmp_path / "demo" / "cells.csv").exists()


@pytest.mark.parametrize(
    ("store", "folder"), [("results/demo.sqlite", "results/demo"), ("cells", "cells-report")]
)
def test_the_report_folder_is_the_store_without_its_suffix(store, folder):
    assert report_folder(store) == folder
