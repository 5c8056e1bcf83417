"""Evaluation with the policy's most likely actions and with sampled ones: both recorded, both seeded."""

from __future__ import annotations

import pytest
import torch

from fir_eval.cell import run_cell
from fir_eval.config import EvalConfig
from fir_eval.grid import Cell, Condition
from fir_memory.errors import ConfigError

LAVA_GAP = "MiniGrid-LavaGapS5-v0"


def test_both_modes_are_recorded_and_the_config_picks_the_headline(tiny):
    argmax = run_cell(Cell(Condition.from_spec("none"), LAVA_GAP, 0, tiny)).metrics
    sampled = run_cell(
        Cell(Condition.from_spec("none"), LAVA_GAP, 0, tiny.replace(eval_sampled=True))
    ).metrics
    assert argmax["eval_sampled_returns"] == sampled["eval_returns"]
    assert sampled["eval_argmax_returns"] == argmax["eval_returns"]
    assert "eval_argmax_returns" not in argmax and "eval_sampled_returns" not in sampled


def test_sampled_evaluation_is_reproducible_and_leaves_the_global_rng_alone():
    from stable_baselines3 import PPO

    from fir_eval.envs import make_training_venv
    from fir_eval.evaluate import evaluate

    model = PPO("MlpPolicy", make_training_venv(LAVA_GAP, 1, 30, seed=0), seed=0, device="cpu")
    torch.manual_seed(123)
    state = torch.random.get_rng_state()
    first = evaluate(model, LAVA_GAP, 6, 30, sampled=True)
    assert torch.equal(torch.random.get_rng_state(), state)
    assert evaluate(model, LAVA_GAP, 6, 30, sampled=True) == first


def test_a_shielded_cell_keeps_its_unshielded_figures_in_the_headline_mode(tiny):
    config = tiny.replace(eval_sampled=True)
    metrics = run_cell(Cell(Condition.from_spec("oracle+shield"), LAVA_GAP, 0, config)).metrics
    for prefix in ("eval_", "eval_argmax_", "eval_unshielded_"):
        assert f"{prefix}success_rate" in metrics


def test_eval_sampled_must_be_a_bool():
    with pytest.raises(ConfigError, match="eval_sampled") as caught:
        EvalConfig(eval_sampled="yes")
    assert caught.value.field == "eval_sampled"
    assert "eval_sampled" not in EvalConfig().to_dict()
    assert EvalConfig(eval_sampled=True).to_dict()["eval_sampled"] is True
