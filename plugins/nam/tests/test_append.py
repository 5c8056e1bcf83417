"""Appending to the NAM memory: writes into the existing matrix in order, refolds, learns from appends."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

import fir_memory
from fir_memory import PhobiaDataset
from fir_memory.minigrid.collection import collect
from fir_memory_nam import NAMMemory, primitives

FAST = {"episodes": 10, "eval_every": 10, "calibration_episodes": 0}
"""A short fit: what is appended is the subject here, not how well the keys were trained."""

IN_ORDER = {"balance": "off", "write_order": "given"}
"""Writing everything at once then writes each example once, in the order given, as appends do."""


@pytest.fixture(scope="module")
def lava_fitted() -> NAMMemory:
    """The default NAM config fitted on lava-only phobia data, seed 0."""
    memory = NAMMemory()
    memory.fit(collect(64, hazards=("lava",), seed=0), seed=0, holdout=0.2)
    return memory


@pytest.fixture
def lava_memory(lava_fitted):
    return copy.deepcopy(lava_fitted)


def append_in_pieces(memory, data: PhobiaDataset, sizes=(1, 7, 2, 13)) -> None:
    start, turn = 0, 0
    while start < len(data):
        stop = start + sizes[turn % len(sizes)]
        memory.append(data.obs[start:stop], data.labels[start:stop])
        start, turn = stop, turn + 1


@pytest.mark.parametrize(
    "config",
    [{"write_mode": "sequential"}, {"erase_probability": 0.0},
     {"balance": "weight", "write_probability": 0.5, "erase_probability": 0.7},
     {"write_mode": "sequential", "balance": "weight", "write_probability": 0.5}],
    ids=["sequential", "additive", "weighted-parallel", "weighted-sequential"],
)  # fmt: skip
def test_appending_in_pieces_equals_writing_in_that_order(phobia, config):
    # The default write mode (parallel, p_w = p_e = 1) is checked by check_backend
    # (tests/test_contract.py), in pieces against one append in the same order.
    train, heldout = phobia
    config = {**IN_ORDER, **config}
    whole = fir_memory.create("nam", **FAST, **config)
    whole.fit(train, seed=0, heldout=heldout)
    pieces = copy.deepcopy(whole)
    pieces.write(train.subset(np.arange(20)))
    append_in_pieces(pieces, train.subset(np.arange(20, len(train))))
    assert pieces.size == whole.size == len(train)
    assert torch.equal(pieces.class_mass, whole.class_mass)
    # Equal up to rounding: the keys of a batch and of its pieces round differently, and so
    # do the blocks of the parallel solve.
    torch.testing.assert_close(pieces.memory, whole.memory, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(pieces.fear(heldout.obs), whole.fear(heldout.obs), atol=1e-5)


def test_with_the_default_config_an_append_writes_its_examples_once_in_order(lava_memory, phobia):
    # Default: balance="resample", write_order="random". The fit's write is resampled and shuffled;
    # an append is neither: exactly one write per example, in the order given, into the current M.
    memory = lava_memory
    _, heldout = phobia
    views = heldout.subset(np.arange(9))
    before_memory, before_mass, before_size = memory.memory.clone(), memory.class_mass.clone(), memory.size
    memory.append(views.obs, views.labels)
    with torch.no_grad():
        keys = memory.keys(memory.encoder.encode(torch.from_numpy(views.obs)))
        values = torch.nn.functional.one_hot(torch.from_numpy(views.labels), 2).float()
        expected = primitives.write_sequence(before_memory, keys, values, 1.0, 1.0)
    torch.testing.assert_close(memory.memory, expected, rtol=1e-5, atol=1e-5)
    counts = torch.bincount(torch.from_numpy(views.labels), minlength=2).float()
    assert torch.equal(memory.class_mass, before_mass + counts)
    assert memory.size == before_size + 9
    # the folded read-out follows the new memory: score equals the unfolded read
    features = memory.encoder.encode(torch.from_numpy(heldout.obs))
    with torch.no_grad():
        unfolded = memory.read_fear(memory.memory, memory.class_mass, memory.keys(features))
        torch.testing.assert_close(memory.score(features), unfolded, rtol=1e-5, atol=1e-5)


def test_an_erasing_append_replaces_what_the_memory_returned_for_the_key(lava_memory, phobia):
    # p_w = p_e = 1: after writing a key with a label, reading that key returns the label.
    _, heldout = phobia
    view = heldout.obs[heldout.labels == 0][:1]
    lava_memory.append(view, np.array([1]))
    with torch.no_grad():
        key = lava_memory.keys(lava_memory.encoder.encode(torch.from_numpy(view)))
        torch.testing.assert_close(primitives.read(lava_memory.memory, key), torch.tensor([[0.0, 1.0]]))


def test_a_checkpoint_after_appends_gives_identical_fear(tmp_path, lava_memory, phobia):
    _, heldout = phobia
    append_in_pieces(lava_memory, heldout.subset(np.arange(30)))
    lava_memory.save(tmp_path / "nam.safetensors")
    loaded = fir_memory.load(tmp_path / "nam.safetensors")
    assert loaded.size == lava_memory.size
    assert np.array_equal(loaded.fear(heldout.obs), lava_memory.fear(heldout.obs))


def test_ball_examples_appended_to_a_lava_memory_raise_its_accuracy_on_ball_views(lava_memory):
    ball, ball_heldout = collect(32, hazards=("ball",), seed=1), collect(128, hazards=("ball",), seed=2)
    before = lava_memory.accuracy(ball_heldout)
    lava_memory.append(ball.obs, ball.labels)
    after = lava_memory.accuracy(ball_heldout)
    assert after >= before + 0.2 and after >= 0.9, (before, after)  # measured: 0.53 -> 0.98


@pytest.mark.parametrize("fitted", [True, False], ids=["fitted-on-lava", "never-fitted"])
def test_a_cleared_memory_learns_from_appends_alone(lava_memory, phobia, fitted):
    train, heldout = phobia
    if fitted:
        memory = lava_memory
    else:  # the Intrinsic Fear baseline: no phobia examples ever, a random key projection
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(0)
            memory = NAMMemory()
    memory.clear()
    assert memory.size == 0 and not memory.fear(heldout.obs).any()
    for start in range(0, len(train), 8):
        memory.append(train.obs[start : start + 8], train.labels[start : start + 8])
    accuracy = memory.accuracy(heldout)
    # measured: 0.93; never fitted 0.66 (0.61-0.80 over initialisation seeds 0-4), chance 0.5
    assert accuracy >= (0.85 if fitted else 0.6), accuracy
