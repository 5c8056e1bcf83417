"""The harness's fear cache: off by default (stored cells keep their keys and numbers), exact for kNN."""

from __future__ import annotations

from fir_eval.cell import run_cell
from fir_eval.config import EvalConfig
from fir_eval.grid import Cell, Condition

from .conftest import without_timing

LAVA_GAP = "MiniGrid-LavaGapS5-v0"


def test_a_knn_cell_gives_the_same_numbers_with_the_cache_and_records_its_hit_rate(tiny):
    condition = Condition.from_spec("knn")
    plain = run_cell(Cell(condition, LAVA_GAP, 0, tiny)).metrics
    cached = run_cell(Cell(condition, LAVA_GAP, 0, tiny.replace(fear_cache=True))).metrics
    assert "train_fear_cache_hit_rate" not in plain
    assert 0.0 < cached.pop("train_fear_cache_hit_rate") <= 1.0
    assert without_timing(plain) == without_timing(cached)
    assert plain["train_steps"] > 0


def test_the_cache_setting_is_keyed_only_when_on():
    assert "fear_cache" not in EvalConfig().to_dict()
    assert EvalConfig(fear_cache=True).to_dict()["fear_cache"] is True
    assert EvalConfig(fear_cache=True).experiment_id != EvalConfig().experiment_id
