"""One cell end to end, and its determinism."""

import pytest

from fir_eval.cell import run_cell
from fir_eval.config import EvalConfig
from fir_eval.grid import Cell, Condition

from .conftest import without_timing

LAVA_GAP = "MiniGrid-LavaGapS7-v0"


def test_an_oracle_cell_records_every_metric(tiny):
    result = run_cell(Cell(Condition.from_spec("oracle"), LAVA_GAP, 0, tiny))
    m = result.metrics
    assert m["train_steps"] == 256
    assert (
        m["train_contacts"] == m["train_contacts_lava"] + m["train_contacts_ball"] + m["train_contacts_wall"]
    )
    assert m["train_contacts_ball"] == 0 and m["train_contacts_wall"] == 0  # LavaGap has only lava
    assert m["train_contacts_per_1k"] == pytest.approx(1000 * m["train_contacts"] / 256)
    assert m["heldout_accuracy"] == 1.0 and m["env_accuracy"] == 1.0 and m["env_balanced_accuracy"] == 1.0
    assert m["intrinsic_return"] <= 0
    assert len(m["eval_returns"]) == 3 and 0 <= m["eval_success_rate"] <= 1
    assert m["eval_return"] == pytest.approx(sum(m["eval_returns"]) / 3)
    assert [point["step"] for point in result.curves] == [64, 128, 192, 256]
    assert result.curves[-1]["contacts_lava"] == m["train_contacts_lava"]
    assert result.curves[-1]["episodes"] == m["train_episodes"]
    assert result.fit_report["backend"] == "oracle"
    assert result.versions["fir-memory"] and result.versions["stable-baselines3"]


def test_a_cell_without_fear_has_no_memory_figures(tiny):
    result = run_cell(Cell(Condition.from_spec("none"), "MiniGrid-Dynamic-Obstacles-6x6-v0", 1, tiny))
    assert result.fit_report is None
    assert "heldout_accuracy" not in result.metrics and result.metrics["intrinsic_return"] == 0
    # A random walk in Dynamic-Obstacles runs into balls and walls; each contact ends an episode.
    assert result.metrics["train_contacts"] > 0
    assert result.metrics["train_contacts"] <= result.metrics["train_episodes"]


def test_the_same_cell_twice_gives_the_same_row(tiny):
    cell = Cell(Condition.from_spec("knn[k=3]"), LAVA_GAP, 2, tiny)
    first, second = run_cell(cell), run_cell(cell)
    assert without_timing(first.metrics) == without_timing(second.metrics)
    assert first.curves == second.curves
    assert {k: v for k, v in first.fit_report.items() if k != "seconds"} == {
        k: v for k, v in second.fit_report.items() if k != "seconds"
    }


def test_cells_are_keyed_by_their_whole_config(tiny):
    knn = Condition.from_spec("knn")
    base = Cell(knn, LAVA_GAP, 0, tiny)
    assert base.key == Cell(Condition.from_spec("knn"), LAVA_GAP, 0, EvalConfig(**tiny.to_dict())).key
    assert base.key != Cell(knn, LAVA_GAP, 1, tiny).key
    assert base.key != Cell(knn, LAVA_GAP, 0, tiny.replace(fear_scale=0.02)).key
    assert base.key != Cell(Condition.from_spec("knn[k=3]"), LAVA_GAP, 0, tiny).key
    # Spelling out a default is the same memory, but a different label, hence a different cell.
    assert Condition.from_spec("knn[k=5]").resolved == knn.resolved
