"""The learned backends' shared fit sequence (EpisodicMemory) and its held-out rules."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import pytest
import torch
from torch import nn

import fir_memory
from fir_memory.backend import (
    DataError,
    EpisodicConfig,
    EpisodicMemory,
    Examples,
    TrainingResult,
    train_episodes,
)


@dataclass
class LinearConfig(EpisodicConfig):
    learn: bool = True
    """Train the weights (False: nothing is trainable)."""


class Linear(EpisodicMemory[LinearConfig]):
    """A logistic read of the features (the support set is ignored), recording what the sequence calls."""

    config_class = LinearConfig

    def build(self, feature_dim: int) -> None:
        self.weight = nn.Parameter(torch.zeros(feature_dim), requires_grad=self.config.learn)
        self.register_buffer("written", torch.zeros(0, dtype=torch.int64))
        self.calls: list[tuple[str, int, int]] = []

    def episode(
        self, support_x: torch.Tensor, support_y: torch.Tensor, query_x: torch.Tensor
    ) -> torch.Tensor:
        return torch.sigmoid(query_x @ self.weight)

    def after_training(self, train: Examples, validation: Examples) -> dict[str, Any]:
        self.calls.append(("after_training", len(train), len(validation)))
        return {"phase_two": True}

    def write_features(self, examples: Examples) -> None:
        self.calls.append(("write_features", len(examples), 0))
        self.written = examples.labels.clone()

    def report_details(self, train: Examples, result: TrainingResult | None) -> dict[str, Any]:
        self.calls.append(("report_details", len(train), -1 if result is None else result.episodes_run))
        return {"written": len(self.written)}

    def score(self, features: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(features @ self.weight)


def test_the_sequence_trains_then_writes_every_example_then_reports(phobia_pair):
    train, heldout = phobia_pair
    memory = Linear(LinearConfig(episodes=20, eval_every=5))
    report = memory.fit(train, seed=0, heldout=heldout)
    assert memory.calls == [
        ("after_training", 128, 512),
        ("write_features", 128, 0),
        ("report_details", 128, 20),
    ]
    assert report.details == {"episodes_run": 20, "reached_target": False, "phase_two": True, "written": 128}
    assert [entry["episode"] for entry in report.history] == [5.0, 10.0, 15.0, 20.0]
    assert all("heldout_accuracy" in entry for entry in report.history)
    assert float(memory.weight.detach().abs().sum()) > 0


def test_nothing_trainable_skips_the_episodes(phobia_pair):
    train, heldout = phobia_pair
    memory = Linear(LinearConfig(learn=False))
    with pytest.warns(fir_memory.FitWarning, match="'Linear' fears all 128 training examples alike"):
        report = memory.fit(train, seed=0, heldout=heldout)  # its untrained weights fear everything 0.5
    assert memory.calls == [("write_features", 128, 0), ("report_details", 128, -1)]
    assert report.history == [] and report.details == {"written": 128}


def test_without_heldout_and_without_target_nothing_is_held_out(phobia_pair):
    train, _ = phobia_pair
    memory = Linear(LinearConfig(episodes=10, eval_every=5))
    report = memory.fit(train, seed=0)
    assert ("after_training", 128, 0) in memory.calls
    assert "validation" not in report.details and report.heldout_accuracy is None
    assert report.history and all("heldout_accuracy" not in entry for entry in report.history)


def test_a_target_without_heldout_stops_on_a_validation_split_of_the_training_examples(phobia_pair):
    train, _ = phobia_pair
    memory = Linear(LinearConfig(episodes=200, eval_every=1, target_accuracy=0.6))
    report = memory.fit(train, seed=0)
    assert report.details["validation"] == {"source": "training examples", "share": 0.2, "size": 26}
    assert ("after_training", 102, 26) in memory.calls  # trained on the rest
    assert ("write_features", 128, 0) in memory.calls  # then every example written
    assert report.details["reached_target"] is True and report.details["episodes_run"] < 200
    assert report.heldout_accuracy is None and report.heldout_size == 0


def test_with_a_heldout_set_the_target_uses_it_and_nothing_is_split(phobia_pair):
    train, heldout = phobia_pair
    memory = Linear(LinearConfig(episodes=50, eval_every=1, target_accuracy=0.6))
    report = memory.fit(train, seed=0, heldout=heldout)
    assert "validation" not in report.details and ("after_training", 128, 512) in memory.calls


def test_the_loop_refuses_a_target_without_heldout_examples():
    features, labels = torch.randn(8, 3), torch.tensor([0, 1] * 4)
    empty = Examples(torch.zeros(0, 3), torch.zeros(0, dtype=torch.int64))
    weight = nn.Parameter(torch.zeros(3))
    with pytest.raises(DataError, match="target_accuracy"):
        train_episodes(
            lambda sx, sy, qx: torch.sigmoid(qx @ weight),
            [weight],
            Examples(features, labels),
            empty,
            EpisodicConfig(target_accuracy=0.9),
        )
