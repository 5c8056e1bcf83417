"""Dense observations: the CartPole danger task, and the example that compares backends on it.

The task (:mod:`fir_memory.cartpole`): states a random policy visits in
gymnasium's CartPole-v1, labelled avoid when ``|angle| > 0.12`` or ``|x| > 2``;
64 shots per class to fit on, 256 per class of other episodes held out.

What each backend learns of it is tested in that backend's own suite
(``plugins/*/tests/test_cartpole.py``): the core suite stands alone, whatever
backends are installed, and trains none of them.
"""

import runpy
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch

import fir_memory
from fir_memory import cartpole
from fir_memory.backend import Examples, FearMemory, MemoryConfig
from fir_memory.cartpole import ANGLE_LIMIT, cartpole_states, danger_labels, danger_pair

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "cartpole_danger.py"


def test_the_task_is_balanced_labelled_by_the_rule_and_deterministic():
    train, heldout = danger_pair(64, 256, seed=0)
    assert train.obs.shape == (128, 4) and heldout.obs.shape == (512, 4)
    assert train.counts == {"avoid": 64, "other": 64} and heldout.counts == {"avoid": 256, "other": 256}
    np.testing.assert_array_equal(danger_labels(train.obs), train.labels)
    assert (np.abs(train.obs[train.labels == 0, 2]) <= ANGLE_LIMIT).all()
    again, _ = danger_pair(64, 256, seed=0)
    np.testing.assert_array_equal(again.obs, train.obs)
    assert not np.isin(train.obs[:, 0], heldout.obs[:, 0]).any()  # other episodes
    assert cartpole_states(10, seed=0).dtype == np.float32


@dataclass
class CentroidConfig(MemoryConfig):
    """Config of a test memory that fears what lies nearer the mean avoid example."""

    temperature: float = 1.0
    """Softness of the choice between the two class centroids."""


class Centroid(FearMemory[CentroidConfig]):
    """Fear from the distances to the mean avoid and the mean other example: learns in no time."""

    config_class = CentroidConfig

    def build(self, feature_dim: int) -> None:
        self.register_buffer("centroids", torch.zeros(2, feature_dim))

    def write_features(self, examples: Examples) -> None:
        x, y = examples.features, examples.labels
        self.centroids = torch.stack([x[y == c].mean(0) for c in (0, 1)])

    def score(self, features: torch.Tensor) -> torch.Tensor:
        logits = -(torch.cdist(features, self.centroids) ** 2) / self.config.temperature
        return logits.softmax(dim=1)[:, 1]


@pytest.fixture
def centroid():
    fir_memory.register_backend("test-centroid", Centroid, override=True)
    yield "test-centroid"
    fir_memory.registry.unregister_backend("test-centroid")


def test_the_example_prints_a_table_of_each_backends_held_out_accuracy(centroid, monkeypatch, capsys):
    specs = f"{centroid},{centroid}[temperature=0.01]"
    monkeypatch.setattr(sys, "argv", [str(EXAMPLE), "--backends", specs, "--seeds", "0", "1"])
    monkeypatch.setattr(torch, "set_num_threads", lambda threads: None)  # the example's, not the suite's
    runpy.run_path(str(EXAMPLE), run_name="__main__")
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "| backend | held-out accuracy, seeds 0, 1 | mean | fit s |"
    assert lines[1] == "| --- | --- | --- | --- |"
    rows = [line.strip("| ").split(" | ") for line in lines[2:]]
    assert [row[0] for row in rows] == [centroid, f"{centroid}[temperature=0.01]"]
    for row, config in zip(rows, ({}, {"temperature": 0.01}), strict=True):
        expected = []
        for seed in (0, 1):
            train, heldout = danger_pair(64, seed=seed)
            memory = fir_memory.create(centroid, encoder="vector", **config)
            expected.append(memory.fit(train, heldout=heldout, seed=seed).heldout_accuracy)
        assert row[1] == " / ".join(f"{value:.3f}" for value in expected)
        assert row[2] == f"{np.mean(expected):.3f}"


def test_the_comparison_command_has_left_the_library_and_says_where_it_went():
    assert not hasattr(cartpole, "main") and not hasattr(cartpole, "compare")
    done = subprocess.run(
        [sys.executable, "-m", "fir_memory.cartpole"], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 1 and "examples/cartpole_danger.py" in done.stderr
