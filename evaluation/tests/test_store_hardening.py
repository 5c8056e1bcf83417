"""The results store and the harness under careless or hostile use (issue 14, points 7, 8, 10, 11, 12).

No cell trains here except the one of point 12 (stopped before PPO): the others
replace ``fir_eval.executors.run_cell`` with a fake.
"""

from __future__ import annotations

import math
import os
import shutil
import sqlite3
import subprocess
import sys
import threading
import time
import uuid
from contextlib import contextmanager
from pathlib import Path

import pytest
import torch

import fir_eval.executors as executors
from fir_eval.cell import CellResult, run_cell
from fir_eval.cli import main
from fir_eval.executors import run_grid
from fir_eval.grid import Cell, Condition, build_grid, default_conditions
from fir_eval.store import ResultStore, StoreError
from fir_memory import FearMemory, register_backend
from fir_memory.errors import BackendImportError
from fir_memory.registry import unregister_backend

from .conftest import tiny_cli_args

ENV = "MiniGrid-DistShift1-v0"


def fake_result(value: float = 0.5, **extra: float) -> CellResult:
    return CellResult(metrics={"eval_return": value, **extra}, curves=[{"step": 1}], fit_report=None,
                      versions={"x": "1"}, wall_seconds=1.0)  # fmt: skip


@pytest.fixture
def fake_cells(monkeypatch):
    """Replace training with a fake that records each cell it is given and sleeps ``delay``."""
    calls: list[str] = []
    state = {"delay": 0.0, "lock": threading.Lock()}

    def fake(cell):
        with state["lock"]:
            calls.append(cell.key)
        time.sleep(state["delay"])
        return fake_result()

    monkeypatch.setattr(executors, "run_cell", fake)
    fake.calls, fake.state = calls, state  # type: ignore[attr-defined]
    return fake


def run_args(store: Path, *extra: str) -> list[str]:
    return ["run", "--envs", ENV, "--workers", "1", "--no-progress", "--quiet", "--store", str(store),
            *tiny_cli_args(), *extra]  # fmt: skip


@contextmanager
def read_only(*paths: Path):
    """Make files and folders unwritable: chmod for a user, chattr +i for root (which ignores modes)."""
    if os.geteuid() != 0:
        modes = {path: path.stat().st_mode for path in paths}
        for path in paths:
            path.chmod(0o555 if path.is_dir() else 0o444)
        try:
            yield
        finally:
            for path, mode in modes.items():
                path.chmod(mode)
        return
    if shutil.which("chattr") is None:
        pytest.skip("running as root without chattr: nothing makes a file read-only")
    done = subprocess.run(["chattr", "+i", *map(str, paths)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"chattr +i is not allowed here: {done.stderr.decode().strip()}")
    try:
        yield
    finally:
        subprocess.run(["chattr", "-i", *map(str, paths)], check=True)


def stored_store(tmp_path: Path, rows: int = 1) -> tuple[Path, list[Cell]]:
    folder = tmp_path / "store"
    folder.mkdir(exist_ok=True)
    path = folder / "r.sqlite"
    cells = [Cell(Condition.from_spec("none"), ENV, seed, _tiny()) for seed in range(rows)]
    with ResultStore(path) as store:
        for cell in cells:
            store.put(cell, fake_result(), run_id="a")
    return path, cells


def _tiny():
    from fir_eval.config import EvalConfig

    from .conftest import TINY

    return EvalConfig(**TINY)


# -- 7. a store that cannot be written is refused before any training --------------------------


def test_7_a_store_that_cannot_be_written_is_refused_before_any_training(tmp_path, fake_cells, capsys):
    path, _ = stored_store(tmp_path)
    with read_only(path, path.parent):
        with pytest.raises(StoreError, match="cannot be written"):
            ResultStore(path)
        assert main(run_args(path, "--backends", "knn", "--seeds", "1")) == 2
    assert fake_cells.calls == []
    err = capsys.readouterr().err
    assert "error: the results store" in err and "cannot be written" in err


def test_7_report_and_list_work_on_a_read_only_store(tmp_path, capsys):
    path, _ = stored_store(tmp_path, rows=2)
    with read_only(path, path.parent):
        assert main(["list", "--store", str(path)]) == 0
        assert "2 cells" in capsys.readouterr().out
        assert main(["report", "--store", str(path)]) == 0
        assert "Final evaluation return" in capsys.readouterr().out
        with ResultStore(path, readonly=True) as store:
            assert len(store.rows()) == 2
    assert sorted(os.listdir(path.parent)) == ["r.sqlite"]


@pytest.mark.parametrize("command", ["report", "list", "plot"])
def test_7_a_mistyped_store_fails_without_creating_anything(tmp_path, command, capsys):
    missing = tmp_path / "typo" / "r.sqlite"
    assert main([command, "--store", str(missing)]) == 2
    assert "no results store at" in capsys.readouterr().err
    assert not (tmp_path / "typo").exists()


# -- 8. two runs on one store split the grid ----------------------------------------------------


def test_8_two_runs_on_one_store_split_the_grid_and_neither_aborts(tmp_path, tiny, fake_cells):
    fake_cells.state["delay"] = 0.2
    cells = build_grid(default_conditions("knn"), [ENV], [0, 1, 2], tiny)
    path = tmp_path / "shared.sqlite"
    ResultStore(path).close()
    summaries, errors = [], []

    def drive():
        try:
            with ResultStore(path) as store:
                summaries.append(run_grid(cells, store, progress=False))
        except Exception as error:  # noqa: BLE001  (reported below)
            errors.append(error)

    threads = [threading.Thread(target=drive) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=60)
    assert errors == []
    assert sorted(fake_cells.calls) == sorted(cell.key for cell in cells)  # each cell ran once
    assert sum(summary.ran for summary in summaries) == len(cells)
    assert all(summary.ran > 0 and not summary.failed for summary in summaries)
    with ResultStore(path) as store:
        rows = store.rows()
    assert len(rows) == len(cells) and len({row.run_id for row in rows}) == 2


def test_8_a_dead_runs_claim_is_taken_over_and_a_live_ones_is_left_alone(tmp_path, tiny, fake_cells):
    cells = build_grid(default_conditions("knn"), [ENV], [0], tiny)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    path = tmp_path / "r.sqlite"
    with ResultStore(path) as store:
        now = time.time()
        db = sqlite3.connect(path)
        with db:
            db.execute("INSERT INTO claims VALUES (?, ?, ?, ?, ?)",
                       (cells[0].key, "dead-run", os.uname().nodename, dead.pid, now))  # fmt: skip
            db.execute("INSERT INTO claims VALUES (?, ?, ?, ?, ?)",
                       (cells[1].key, "live-run", os.uname().nodename, os.getpid(), now))  # fmt: skip
        db.close()
        summary = run_grid(cells, store, progress=False)
        assert store.done_keys() == {cells[0].key, cells[2].key}
    assert summary.ran == 2 and summary.elsewhere == [cells[1].label]
    assert cells[1].key not in fake_cells.calls


def test_8_a_seed_given_twice_runs_once(tmp_path, fake_cells, capsys):
    assert main(run_args(tmp_path / "r.sqlite", "--backends", "knn", "--seed-list", "0,0,1")) == 0
    assert len(fake_cells.calls) == 3 * 2 and len(set(fake_cells.calls)) == 6
    assert "seed 0 is given twice" in capsys.readouterr().err
    assert len(default_conditions("knn,knn[k=5]")) == 3  # none, oracle, knn


def test_8_a_cell_given_twice_to_run_grid_runs_once(tmp_path, tiny, fake_cells):
    cells = build_grid(default_conditions("knn"), [ENV], [0, 0], tiny)
    with ResultStore(tmp_path / "r.sqlite") as store:
        summary = run_grid(cells, store, progress=False)
    assert summary.ran == 3 and summary.duplicates == 3 and not summary.failed


# -- 10. one corrupt row does not take report and run down ----------------------------------------


@pytest.mark.parametrize("damage", ["{broken", "[1, 2]", "null"])
def test_10_a_corrupt_row_is_skipped_and_named(tmp_path, damage, fake_cells, capsys):
    path, cells = stored_store(tmp_path, rows=2)
    db = sqlite3.connect(path)
    with db:
        db.execute("UPDATE cells SET metrics = ? WHERE key = ?", (damage, cells[0].key))
    db.close()
    with ResultStore(path) as store:
        assert [row.key for row in store.rows()] == [cells[1].key]
        assert [key for key, _ in store.corrupt] == [cells[0].key]
    assert main(["report", "--store", str(path)]) == 0
    assert cells[0].key in capsys.readouterr().err
    assert main(run_args(path, "--backends", "none", "--seeds", "2")) == 0
    assert cells[0].key in capsys.readouterr().err


# -- 11. a plugin that fails to import does not refuse the default run -----------------------------


def _broken_plugin(root: Path) -> None:
    module = f"broken_plugin_{uuid.uuid4().hex[:8]}"
    (root / f"{module}.py").write_text("raise ImportError('needs a GPU driver')\n")
    info = root / "fir_memory_broken-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fir-memory-broken\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[fir_memory.backends]\nbroken = {module}:BrokenMemory\n")


def test_11_a_broken_plugin_is_skipped_by_default_and_an_error_when_named(
    tmp_path, monkeypatch, fake_cells, capsys
):
    monkeypatch.syspath_prepend(str(tmp_path))
    _broken_plugin(tmp_path)
    with pytest.warns(UserWarning, match="fir-memory-broken.*needs a GPU driver"):
        conditions = default_conditions()
    assert "broken" not in {condition.backend for condition in conditions}
    assert {"knn", "oracle"} <= {condition.backend for condition in conditions}
    with pytest.raises(BackendImportError, match="fir-memory-broken"):
        default_conditions("broken")
    assert main(run_args(tmp_path / "r.sqlite", "--seeds", "1")) == 0
    err = capsys.readouterr().err
    assert "warning" in err and "fir-memory-broken" in err
    assert main(run_args(tmp_path / "r.sqlite", "--seeds", "1", "--backends", "broken")) == 2


# -- 12. a score that is inf or NaN is never stored ----------------------------------------------------


class InfiniteMemory(FearMemory):
    requires_fit = False

    def score(self, features):
        return torch.full((features.shape[0],), math.inf)


def test_12_a_memory_that_scores_inf_fails_its_cell(tiny):
    register_backend("test-infinite", InfiniteMemory, override=True)
    try:
        cell = Cell(Condition.from_spec("test-infinite"), ENV, 0, tiny)
        started = time.perf_counter()
        with pytest.raises(ValueError, match="finite"):
            run_cell(cell)
        assert time.perf_counter() - started < 60
    finally:
        unregister_backend("test-infinite")


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_12_a_result_with_a_non_finite_value_is_never_stored(tmp_path, tiny, monkeypatch, value):
    cell = Cell(Condition.from_spec("none"), ENV, 0, tiny)
    with ResultStore(tmp_path / "r.sqlite") as store:
        with pytest.raises(StoreError, match="not finite.*eval_return"):
            store.put(cell, fake_result(value), run_id="a")
        monkeypatch.setattr(executors, "run_cell", lambda cell: fake_result(0.5, train_return=value))
        summary = run_grid([cell], store, progress=False)
        assert summary.ran == 0 and len(summary.failed) == 1 and "train_return" in summary.failed[0][1]
        assert store.done_keys() == set()
