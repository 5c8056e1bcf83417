"""Appending to the NTM-style memory: equal to writing at once, usage, checkpoints, learning from appends."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

import fir_memory
from fir_memory import PhobiaDataset
from fir_memory.minigrid.collection import collect
from fir_memory_ntm.memory import MemoryState

FAST = {"episodes": 10, "eval_every": 10}
"""A short fit: what is appended is the subject here, not how well the controller was trained."""


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Small matrices: on a shared CPU a second thread only waits for a core."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def lava_fitted(one_thread):
    """The default ntm config fitted on lava-only phobia data, seed 0."""
    memory = fir_memory.create("ntm")
    memory.fit(collect(64, hazards=("lava",), seed=0), seed=0, holdout=0.2)
    return memory


@pytest.fixture
def lava_memory(lava_fitted):
    return copy.deepcopy(lava_fitted)


def append_in_pieces(memory, data: PhobiaDataset, sizes=(1, 6, 3, 11), score=None) -> None:
    start, turn = 0, 0
    while start < len(data):
        stop = start + sizes[turn % len(sizes)]
        memory.append(data.obs[start:stop], data.labels[start:stop])
        if score is not None:
            memory.fear(score)
        start, turn = stop, turn + 1


@pytest.mark.parametrize(
    "config", [{"slots": 300}, {"head": "free", "activation": "tanh"}],
    ids=["300-slots", "free-tanh"],
)  # fmt: skip
def test_appending_in_pieces_equals_writing_at_once(phobia, config):
    # One slot per example (the default) and a full capped memory (slots=64) are checked by
    # check_backend (tests/test_memory.py): here a capped memory not yet full, and the free head.
    train, heldout = phobia
    whole = fir_memory.create("ntm", **FAST, **config)
    whole.fit(train, seed=0, heldout=heldout)
    pieces = copy.deepcopy(whole)
    pieces.write(train.subset(np.arange(20)))
    append_in_pieces(pieces, train.subset(np.arange(20, len(train))), score=heldout.obs[:2])
    pieces.sync()
    slots = config.get("slots")
    assert pieces.size == whole.size == (len(train) if slots is None else min(slots, len(train)))
    np.testing.assert_allclose(pieces.fear(heldout.obs), whole.fear(heldout.obs), atol=1e-6)
    torch.testing.assert_close(pieces.memory, whole.memory)
    torch.testing.assert_close(pieces.usage, whole.usage)
    assert torch.equal(pieces.label_memory, whole.label_memory)
    assert torch.equal(pieces.written, whole.written)
    torch.testing.assert_close(pieces.slot_readout, whole.slot_readout)


def test_with_one_slot_per_example_an_append_grows_the_slots_and_leaves_the_old_ones(lava_memory, phobia):
    memory = lava_memory
    _, heldout = phobia
    stored = memory.size
    old = {name: getattr(memory, name).clone() for name in ("memory", "slot_keys", "slot_readout")}
    memory.append(heldout.obs[:1], heldout.labels[:1])
    pointer = memory.memory.data_ptr()
    memory.append(heldout.obs[1:3], heldout.labels[1:3])
    assert memory.memory.data_ptr() == pointer  # written into spare capacity, nothing copied
    assert memory.size == stored + 3 and memory.memory.shape == (stored + 3, memory.config.width)
    for name, before in old.items():
        assert torch.equal(getattr(memory, name)[:stored], before), name
    assert memory.written.all() and memory.label_memory[stored:].tolist() == heldout.labels[:3].tolist()


def test_usage_is_filled_in_from_its_closed_form_before_a_checkpoint(tmp_path, lava_memory, phobia):
    memory = lava_memory
    _, heldout = phobia
    append_in_pieces(memory, heldout.subset(np.arange(25)))
    assert memory._usage_stale  # no O(N) decay of every slot per append
    memory.save(tmp_path / "ntm.safetensors")
    assert not memory._usage_stale
    count = memory.size
    expected = memory.config.usage_decay ** torch.arange(count - 1, -1, -1, dtype=torch.float32)
    assert torch.equal(memory.usage, expected)
    # the same usage as the batched writes of the whole sequence give
    state = memory.write_slots(memory.empty_state(count), torch.zeros(count, 539), torch.zeros(count).long())
    torch.testing.assert_close(state.usage, memory.usage)
    loaded = fir_memory.load(tmp_path / "ntm.safetensors")
    assert torch.equal(loaded.usage, memory.usage) and loaded.size == count
    assert np.array_equal(loaded.fear(heldout.obs), memory.fear(heldout.obs))
    for target in (memory, loaded):
        target.append(heldout.obs[25:30], heldout.labels[25:30])
    assert np.array_equal(loaded.fear(heldout.obs), memory.fear(heldout.obs))


def test_the_fast_read_equals_the_training_read_after_appends(lava_memory, phobia):
    memory = lava_memory
    _, heldout = phobia
    append_in_pieces(memory, heldout.subset(np.arange(40)))
    features = memory.encoder.encode(memory.encoder.batch(heldout.obs)[0])
    state = MemoryState(memory.memory, memory.label_memory, memory.usage, memory.written)
    with torch.no_grad():
        torch.testing.assert_close(memory.score(features), memory.read_fear(state, features))


def test_a_capped_memory_overwrites_its_least_used_slots(phobia):
    train, heldout = phobia
    memory = fir_memory.create("ntm", slots=8, **FAST)
    memory.fit(train, seed=0, heldout=heldout)
    memory.sync()
    oldest = int(torch.argmin(memory.usage))
    memory.append(heldout.obs[:1], heldout.labels[:1])
    assert memory.size == 8 and memory.memory.shape[0] == 8
    assert int(torch.argmax(memory.usage)) == oldest  # the new example took the least-used slot
    assert memory.label_memory[oldest] == heldout.labels[0]


@pytest.mark.xfail(
    strict=True,
    reason="known limitation: a controller trained on lava alone learns to ignore the ball features "
    "(weight decay prunes them), so ball-facing views get the keys of wall-facing ones and appended "
    "ball examples cannot be told apart from them; measured on seeds 0-2: 0.57 -> 0.55, 0.57 -> 0.54, "
    "0.60 -> 0.58. Teaching the NTM a new hazard needs a fit (or a controller that was shown it).",
)
def test_ball_examples_appended_to_a_lava_memory_raise_its_accuracy_on_ball_views(lava_memory):
    ball, ball_heldout = collect(32, hazards=("ball",), seed=1), collect(128, hazards=("ball",), seed=2)
    before = lava_memory.accuracy(ball_heldout)
    lava_memory.append(ball.obs, ball.labels)
    assert lava_memory.accuracy(ball_heldout) >= before + 0.05


def test_a_cleared_memory_learns_from_appends_alone(lava_memory, phobia):
    train, heldout = phobia
    lava_memory.clear()
    assert lava_memory.size == 0 and not lava_memory.fear(heldout.obs).any()
    for start in range(0, len(train), 8):
        lava_memory.append(train.obs[start : start + 8], train.labels[start : start + 8])
    accuracy = lava_memory.accuracy(heldout)
    assert accuracy >= 0.68, accuracy  # measured: 0.75 (controller fitted on lava only)
