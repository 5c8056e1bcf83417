"""A grid killed with SIGKILL loses no finished cell, and a rerun runs only the rest."""

import os
import signal
import subprocess
import sys
import time

from fir_eval.cli import main
from fir_eval.store import ResultStore

from .conftest import tiny_cli_args

GRID = ["run", "--backends", "knn", "--envs", "MiniGrid-DistShift1-v0", "--seeds", "3",
        "--workers", "1", "--no-progress", "--quiet", *tiny_cli_args()]  # fmt: skip
CELLS = 3 * 3  # none, oracle, knn x 3 seeds


def test_kill_then_resume(tmp_path):
    store_path = tmp_path / "results.sqlite"
    process = subprocess.Popen(
        [sys.executable, "-m", "fir_eval.cli", *GRID, "--store", str(store_path)],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 120
    stored = 0
    try:
        while time.monotonic() < deadline and process.poll() is None:
            if store_path.exists():
                with ResultStore(store_path) as store:
                    stored = len(store.done_keys())
                if stored >= 2:
                    break
            time.sleep(0.1)
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    assert 2 <= stored < CELLS, f"the kill came too late or too early ({stored} stored)"

    with ResultStore(store_path) as store:
        before = {row.key: row for row in store.rows()}
    assert len(before) < CELLS
    assert len({row.run_id for row in before.values()}) == 1

    assert main([*GRID, "--store", str(store_path)]) == 0
    with ResultStore(store_path) as store:
        after = {row.key: row for row in store.rows()}
    assert len(after) == CELLS
    for key, row in before.items():  # nothing finished was lost or rerun
        assert after[key].run_id == row.run_id and after[key].finished_at == row.finished_at
    new_runs = {row.run_id for key, row in after.items() if key not in before}
    assert len(new_runs) == 1 and new_runs.isdisjoint({row.run_id for row in before.values()})

    assert main([*GRID, "--store", str(store_path)]) == 0  # a third run has nothing left to do
    with ResultStore(store_path) as store:
        assert {row.key: row.run_id for row in store.rows()} == {k: r.run_id for k, r in after.items()}
