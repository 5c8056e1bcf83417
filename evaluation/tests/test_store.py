import sqlite3

import pytest

from fir_eval.cell import CellResult
from fir_eval.grid import Cell, Condition
from fir_eval.store import ResultStore, StoreError


def fake_result(value: float) -> CellResult:
    return CellResult(metrics={"eval_return": value, "first_success_step": None}, curves=[{"step": 1}],
                      fit_report=None, versions={"x": "1"}, wall_seconds=1.5)  # fmt: skip


def test_a_stored_cell_reads_back_whole(tmp_path, tiny):
    cell = Cell(Condition.from_spec("knn"), "MiniGrid-DistShift1-v0", 3, tiny, preset="quick")
    with ResultStore(tmp_path / "r.sqlite") as store:
        store.put(cell, fake_result(0.5), run_id="run-a")
        assert store.done_keys() == {cell.key}
    with ResultStore(tmp_path / "r.sqlite") as store:
        (row,) = store.rows()
    assert (row.condition, row.backend, row.env_id, row.seed, row.preset) == (
        "knn",
        "knn",
        cell.env_id,
        3,
        "quick",
    )
    assert row.metrics == {"eval_return": 0.5, "first_success_step": None}
    assert row.config == tiny.to_dict() and row.backend_config == cell.condition.resolved
    assert row.experiment == tiny.experiment_id and row.run_id == "run-a"


def test_a_key_is_never_overwritten(tmp_path, tiny):
    cell = Cell(Condition.from_spec("none"), "MiniGrid-DistShift1-v0", 0, tiny)
    with ResultStore(tmp_path / "r.sqlite") as store:
        store.put(cell, fake_result(0.1), run_id="a")
        with pytest.raises(StoreError, match="already stored"):
            store.put(cell, fake_result(0.9), run_id="b")
        assert store.rows()[0].metrics["eval_return"] == 0.1


def test_rows_filter_by_experiment_and_preset(tmp_path, tiny):
    other = tiny.replace(total_steps=512)
    with ResultStore(tmp_path / "r.sqlite") as store:
        store.put(Cell(Condition.from_spec("none"), "E", 0, tiny, "quick"), fake_result(0), run_id="a")
        store.put(Cell(Condition.from_spec("none"), "E", 0, other, "paper"), fake_result(1), run_id="a")
        assert len(store.rows()) == 2
        assert [r.preset for r in store.rows(experiment=other.experiment_id)] == ["paper"]
        assert [r.config["total_steps"] for r in store.rows(preset="quick")] == [256]
        assert {e for e, *_ in store.experiments()} == {tiny.experiment_id, other.experiment_id}


def test_a_file_that_is_not_a_store_is_refused(tmp_path):
    path = tmp_path / "notes.sqlite"
    path.write_text("these are notes, not a database\n" * 10)
    with pytest.raises(StoreError, match="not a fir-eval results store"):
        ResultStore(path)
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as db:
        db.executescript(
            "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT);"
            "INSERT INTO meta VALUES ('schema_version', '9');"
        )
    with pytest.raises(StoreError, match="schema version 9"):
        ResultStore(other)
