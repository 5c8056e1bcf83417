"""Reading a store is light: ``fir-eval report``, ``plot`` and ``list`` never import the trainer."""

from __future__ import annotations

import json
import subprocess
import sys

from fir_eval.cell import CellResult
from fir_eval.grid import Cell, Condition
from fir_eval.store import ResultStore

TRAINER = ("stable_baselines3", "sb3_contrib", "fir_eval.cell", "fir_eval.executors", "fir_eval.evaluate")
"""Modules only ``fir-eval run`` (and ``field``) may import."""

PROBE = """
import json, sys
from fir_eval.cli import main
store, out = sys.argv[1], sys.argv[2]
codes = [main(["report", "--store", store, "--out", out]), main(["plot", "--store", store, "--out", out]),
         main(["list", "--store", store])]
print(json.dumps({"codes": codes, "loaded": [m for m in json.loads(sys.argv[3]) if m in sys.modules]}))
"""


def _small_store(path, tiny) -> None:
    curve = [{"step": s, "return": 0.1 * s, "success_rate": 0.5, "contacts_lava": s} for s in (64, 128)]
    with ResultStore(path) as store:
        for spec in ("none", "oracle", "knn", "none+lagrangian"):
            for env in ("MiniGrid-LavaGapS5-v0", "MiniGrid-DistShift1-v0"):
                for seed in (0, 1):
                    metrics = {"eval_success_rate": 0.5 + 0.1 * seed, "train_contacts": 10 + seed,
                               "eval_return": 0.4, "first_success_step": 64, "env_balanced_accuracy": 0.8,
                               "heldout_accuracy": 0.9}  # fmt: skip
                    cell = Cell(Condition.from_spec(spec), env, seed, tiny, "quick")
                    store.put(cell, CellResult(metrics, curve, None, {"x": "1"}, 1.0), run_id="test")


def test_report_plot_and_list_leave_the_trainer_unimported(tmp_path, tiny):
    store = tmp_path / "small.sqlite"
    _small_store(store, tiny)
    probe = subprocess.run(
        [sys.executable, "-c", PROBE, str(store), str(tmp_path / "out"), json.dumps(TRAINER)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert probe.returncode == 0, probe.stderr
    result = json.loads(probe.stdout.strip().splitlines()[-1])
    assert result["codes"] == [0, 0, 0], probe.stderr
    assert (tmp_path / "out" / "report.md").exists() and (tmp_path / "out" / "pareto.png").exists()
    assert result["loaded"] == []
