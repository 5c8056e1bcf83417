"""The Ray executor on a local instance gives the same rows as the local one."""

import pytest

from fir_eval.executors import run_grid
from fir_eval.grid import build_grid, default_conditions
from fir_eval.store import ResultStore

from .conftest import without_timing

pytest.importorskip("ray", reason="Ray is not installed: the Ray executor needs the harness's ray extra")


def test_ray_and_local_executors_store_the_same_rows(tmp_path, tiny):
    cells = build_grid(default_conditions(["knn"]), ["MiniGrid-DistShift1-v0"], [0], tiny)
    with ResultStore(tmp_path / "local.sqlite") as local, ResultStore(tmp_path / "ray.sqlite") as remote:
        assert run_grid(cells, local, workers=1, progress=False).ran == 3
        summary = run_grid(cells, remote, workers=2, executor="ray", progress=False)
        assert summary.ran == 3 and not summary.failed
        expected = {row.key: row for row in local.rows()}
        got = {row.key: row for row in remote.rows()}
    assert set(got) == set(expected)
    for key, row in got.items():
        assert without_timing(row.metrics) == without_timing(expected[key].metrics)
        assert row.curves == expected[key].curves
        assert row.worker != expected[key].worker  # it really ran elsewhere
