"""The continuous-control example's pieces: failure data from InvertedPendulum, a memory, SAC with fear.

The comparison itself (thousands of SAC steps, three seeds) is the example script and
the slow benchmark ``benchmarks/test_continuous_control.py``; this checks the plumbing.
"""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

import fir_memory

pytest.importorskip("mujoco")

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "sac_inverted_pendulum.py"


@pytest.fixture(scope="module")
def example():
    spec = importlib.util.spec_from_file_location("sac_inverted_pendulum", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_failure_states_are_labelled_avoid_and_far_states_other(example):
    data = example.failure_dataset(32, seed=0)
    assert data.counts == {"avoid": 32, "other": 32} and data.obs.shape == (64, 4)
    angles = np.abs(data.obs[:, 1])
    assert angles[data.labels == 1].mean() > 2 * angles[data.labels == 0].mean()  # falls lean far
    memory = fir_memory.create("knn", encoder="vector")
    assert memory.fit(data, heldout=example.failure_dataset(64, seed=1)).heldout_accuracy > 0.8


def test_sac_trains_with_the_fear_reward_and_counts_falls(example):
    memory = fir_memory.create("knn", encoder="vector")
    memory.fit(example.failure_dataset(32, seed=0), heldout=example.failure_dataset(32, seed=1))
    run = example.train(memory, seed=0, steps=520, scale=0.1)  # 20 gradient steps
    assert run.episodes > 0 and 0 < run.falls <= run.episodes
    assert run.condition == "knn fear" and np.isfinite(run.final_return)
