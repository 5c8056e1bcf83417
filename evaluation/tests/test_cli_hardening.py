"""fir-eval under hostile input (issue 28, items 4, 5 and 6): one ``error:`` line, exit status 2, or a
skipped row named by its key; never a raw traceback. Nothing here trains."""

from __future__ import annotations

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
    data = bytearray(store_copy.read_bytes())
    page = 4096
    for start in range(2 * page, len(data), page):  # every page but the header's
        data[start + 8 : start + 200] = b"\xff" * 192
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
