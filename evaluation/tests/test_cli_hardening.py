"""fir-eval under hostile input (issue 28, items 4, 5 and 6): one ``error:`` line, exit status 2, or a
skipped row named by its key; never a raw traceback. Nothing here trains."""

from __future__ import annotations

import errno
import json
import sqlite3
from pathlib import Path

import pytest

STUDY = Path(__file__).resolve().parents[1] / "results" / "study" / "budgets.sqlite"


def run_cli(argv: list[str], capsys) -> tuple[int, str, str]:
    from fir_eval.cli import main

    code = main(argv)
    printed = capsys.readouterr()
    return code, printed.out, printed.err


def one_error(err: str, command: str) -> str:
    lines = [line for line in err.splitlines() if "error:" in line]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"fir-eval {command}: error: ")
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture
def store_copy(tmp_path) -> Path:
    """A copy of a small committed store (10 cells, two experiments)."""
    path = tmp_path / "cells.sqlite"
    db = sqlite3.connect(f"file:{STUDY}?mode=ro", uri=True)
    copy = sqlite3.connect(path)
    db.backup(copy)
    copy.execute("PRAGMA journal_mode=DELETE")
    copy.close()
    db.close()
    return path


def edit_latest_row(path: Path, column: str, edit) -> str:
    db = sqlite3.connect(path)
    key, text = db.execute(f"SELECT key, {column} FROM cells ORDER BY finished_at DESC LIMIT 1").fetchone()
    db.execute(f"UPDATE cells SET {column} = ? WHERE key = ?", (json.dumps(edit(json.loads(text))), key))
    db.commit()
    db.close()
    return key


# -- item 4: damaged stores -----------------------------------------------------------------------


@pytest.mark.parametrize("command", ["list", "report"])
def test_a_store_without_its_cells_table_is_one_error(store_copy, command, capsys):
    db = sqlite3.connect(store_copy)
    db.execute("DROP TABLE cells")
    db.commit()
    db.close()
    code, _, err = run_cli([command, "--store", str(store_copy)], capsys)
    assert code == 2
    line = one_error(err, command)
    assert "no such table: cells" in line and "expected the tables" in line


@pytest.mark.parametrize("command", ["list", "report"])
def test_a_damaged_store_page_is_one_error(store_copy, command, capsys):
    db = sqlite3.connect(store_copy)
    page = db.execute("PRAGMA page_size").fetchone()[0]
    (root,) = db.execute("SELECT rootpage FROM sqlite_master WHERE name = 'cells'").fetchone()
    db.close()
    data = bytearray(store_copy.read_bytes())
    start = (root - 1) * page  # the cells table's own page: the schema and meta still read
    data[start : start + 64] = b"\xff" * 64
    store_copy.write_bytes(bytes(data))
    code, _, err = run_cli([command, "--store", str(store_copy)], capsys)
    assert code == 2
    line = one_error(err, command)
    assert str(store_copy) in line


def test_a_row_with_a_non_numeric_total_steps_is_skipped_by_name(store_copy, tmp_path, capsys):
    key = edit_latest_row(store_copy, "config", lambda config: {**config, "total_steps": "lots"})
    code, out, err = run_cli(["report", "--store", str(store_copy), "--out", str(tmp_path / "r")], capsys)
    assert code == 0
    assert f"skipped a corrupt row of {store_copy}, key {key}" in err
    assert "config.total_steps must be a whole number > 0, got 'lots'" in err
    assert "Traceback" not in err and out.startswith("# ")


@pytest.mark.parametrize(
    "edit, reason",
    [
        (lambda curves: ["a", "b"], "curves[0] must be a JSON object"),
        (lambda curves: [{**point, "return": "y"} for point in curves], "curves[0].return must be a finite"),
        (
            lambda curves: [{**point, "step": "x"} for point in curves],
            "curves[0].step must be a whole number",
        ),
    ],
)
def test_strings_in_curves_skip_the_row_by_name(store_copy, tmp_path, edit, reason, capsys):
    key = edit_latest_row(store_copy, "curves", edit)
    code, _, err = run_cli(["plot", "--store", str(store_copy), "--out", str(tmp_path / "p")], capsys)
    assert code == 0, err
    assert f"key {key}: ValueError: {reason}" in err
    assert (tmp_path / "p" / "learning_curves.png").exists()


# -- item 4: fir-eval run and field refuse bad arguments up front -----------------------------------


@pytest.fixture
def no_training(monkeypatch):
    """Any cell that would run fails the test: each refusal below comes before the grid."""
    import fir_eval.executors as executors

    def refuse(*args, **kwargs):
        raise AssertionError("a cell ran")

    monkeypatch.setattr(executors, "run_grid", refuse)


@pytest.mark.parametrize(
    "argv, said",
    [
        (["--workers=0"], "--workers takes a number of parallel cells in [1, 1024], got 0"),
        (["--workers=-1"], "--workers takes a number of parallel cells in [1, 1024], got -1"),
        (["--steps", "100000000000000"], "asks for 100000000000000 PPO steps per cell; at most 1000000000"),
        (["--set", "env_steps=LavaGapS7=2000000000"], "env_steps LavaGapS7 asks for 2000000000 PPO steps"),
        (["--seed-list", "0,4294967296"], "--seed-list takes seeds in [0, 2**32), got 4294967296"),
        (["--seed-list", "1_0"], "--seed-list takes comma-separated integers"),
        (["--seeds", "100000"], "--seeds takes a number of seeds in [1, 10000], got 100000"),
        (["--envs", "NotAnEnv-v0"], "'NotAnEnv-v0' is not a registered environment"),
        (["--envs", "MiniGrid-LavaGapS7-v0,CartPole-v1"], "'CartPole-v1' is not a MiniGrid environment"),
    ],
)
def test_run_refuses_bad_arguments_before_any_cell(tmp_path, no_training, argv, said, capsys):
    store = tmp_path / "r.sqlite"
    code, _, err = run_cli(
        ["run", "--backends", "knn", "--no-progress", "--store", str(store), *argv], capsys
    )
    assert code == 2
    assert said in one_error(err, "run")
    assert not store.exists()


@pytest.mark.parametrize(
    "argv, said",
    [
        (["--env", "NotAnEnv-v0"], "--env 'NotAnEnv-v0' is not a registered environment"),
        (["--env", "CartPole-v1"], "--env 'CartPole-v1' is not a MiniGrid environment"),
        (
            ["--env", "MiniGrid-LavaGapS7-v0", "--env-seed=-1"],
            "a seed is a whole number in [0, 2**32), got '-1'",
        ),
        (["--env", "MiniGrid-LavaGapS7-v0", "--seed", "99999999999999999999999"], "a seed is a whole number"),
    ],
)
def test_field_refuses_bad_environments_and_seeds(tmp_path, argv, said, capsys):
    try:
        code, _, err = run_cli(["field", "--backend", "knn", "--out", str(tmp_path / "f.png"), *argv], capsys)
    except SystemExit as stopped:  # argparse's refusals
        code, err = stopped.code, capsys.readouterr().err
    assert code == 2
    assert said in one_error(err, "field")
    assert not (tmp_path / "f.png").exists()


def test_field_out_an_existing_folder_writes_into_it(tmp_path, capsys):
    folder = tmp_path / "figures"
    folder.mkdir()
    code, out, _ = run_cli(["field", "--backend", "oracle", "--env", "MiniGrid-LavaGapS5-v0", "--shots", "8",
                            "--out", str(folder)], capsys)  # fmt: skip
    assert code == 0
    written = folder / "field-oracle-LavaGapS5.png"
    assert out.strip() == str(written) and written.stat().st_size > 1000
    assert not (tmp_path / "figures.png").exists()


# -- item 5: a full disk loses no trained cell ----------------------------------------------------


@pytest.fixture
def fake_training(monkeypatch):
    """Cells "train" instantly; the keys they were given are recorded."""
    import fir_eval.executors as executors
    from fir_eval.cell import CellResult

    calls: list[str] = []

    def fake(cell):
        calls.append(cell.key)
        return CellResult(metrics={"eval_return": 0.5}, curves=[{"step": 1, "return": 0.25}], fit_report=None,
                          versions={"x": "1"}, wall_seconds=1.0)  # fmt: skip

    monkeypatch.setattr(executors, "run_cell", fake)
    monkeypatch.setattr(executors, "FULL_RETRY_SECONDS", 0.0)
    return calls


def full_disk_after(monkeypatch, stored: int) -> list[int]:
    """Let ``stored`` cells be written, then make every write of the store fail with ENOSPC until the
    returned list is cleared (space freed)."""
    from fir_eval.store import ResultStore

    real, attempts = ResultStore.put, []

    def put(self, cell, result, *, run_id):
        if attempts is not None and attempts != [None]:
            attempts.append(1)
            if len(attempts) > stored:
                raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, cell, result, run_id=run_id)

    monkeypatch.setattr(ResultStore, "put", put)
    return attempts


def run_args(store: Path) -> list[str]:
    return ["run", "--backends", "knn", "--envs", "MiniGrid-DistShift1-v0", "--seeds", "2", "--workers", "1",
            "--no-progress", "--quiet", "--store", str(store)]  # fmt: skip


def test_a_full_disk_keeps_the_trained_cell_releases_claims_and_is_one_error(
    tmp_path, fake_training, monkeypatch, capsys
):
    store = tmp_path / "r.sqlite"
    attempts = full_disk_after(monkeypatch, stored=1)
    code, _, err = run_cli(run_args(store), capsys)
    assert code == 2
    line = one_error(err, "run")
    assert "is full ([Errno 28] No space left on device)" in line and "trained but was not stored" in line
    assert len(fake_training) == 2 and len(attempts) == 3  # the second cell: stored, retried once, kept
    kept = list((tmp_path / "r.sqlite.unsaved").glob("*.json"))
    assert len(kept) == 1 and repr(str(kept[0])) in line
    assert json.loads(kept[0].read_text())["result"]["metrics"] == {"eval_return": 0.5}
    db = sqlite3.connect(store)
    assert db.execute("SELECT COUNT(*) FROM cells").fetchone() == (1,)
    assert db.execute("SELECT COUNT(*) FROM claims").fetchone() == (0,)  # no stale claim
    db.close()

    attempts[:] = [None]  # space again: the next run stores the kept result without training it
    key = kept[0].stem
    assert key == fake_training[1]
    code, _, err = run_cli(run_args(store), capsys)
    assert code == 0, err
    assert "stored 1 cells whose results an earlier run kept" in err
    assert fake_training.count(key) == 1 and len(fake_training) == 2 + 4  # the other four trained
    assert not kept[0].exists()
    db = sqlite3.connect(store)
    assert db.execute("SELECT COUNT(*) FROM cells").fetchone() == (6,)
    db.close()


def test_a_write_that_succeeds_on_the_retry_stores_the_cell(tmp_path, fake_training, monkeypatch, capsys):
    from fir_eval.store import ResultStore

    real, failures = ResultStore.put, [1]

    def put(self, cell, result, *, run_id):
        if failures:
            failures.pop()
            raise sqlite3.OperationalError("database or disk is full")
        return real(self, cell, result, run_id=run_id)

    monkeypatch.setattr(ResultStore, "put", put)
    code, _, err = run_cli(run_args(tmp_path / "r.sqlite"), capsys)
    assert code == 0, err
    assert "ran 6, skipped 0 already stored, failed 0" in err
    assert not (tmp_path / "r.sqlite.unsaved").exists()


def test_a_full_disk_when_claiming_stops_before_training(tmp_path, fake_training, monkeypatch, capsys):
    from fir_eval.store import ResultStore

    def claim(self, key, run_id):
        raise sqlite3.OperationalError("database or disk is full")

    monkeypatch.setattr(ResultStore, "claim", claim)
    code, _, err = run_cli(run_args(tmp_path / "r.sqlite"), capsys)
    assert code == 2
    line = one_error(err, "run")
    assert "is full (database or disk is full): the run stopped before cell" in line
    assert "no trained cell lost" in line and fake_training == []
