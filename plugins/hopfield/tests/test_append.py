"""Appending to the Hopfield memory: equal to writing at once, the lazy class term, learning from appends.

check_backend (tests/test_memory.py) checks appends in pieces and a cleared memory for the
configs it runs; here are the other configs and the Hopfield-specific mechanics.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

import fir_memory
from fir_memory import PhobiaDataset, create
from fir_memory.minigrid.collection import collect

FAST = {"episodes": 10, "eval_every": 10}
"""A short fit: what is appended is the subject here, not how well the projection was trained."""


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Small matrices: on a shared CPU a second thread only waits for a core."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def lava_fitted(one_thread):
    """A default (trained-mode) memory fitted on lava-only phobia data, seed 0."""
    memory = create("hopfield")
    memory.fit(collect(64, hazards=("lava",), seed=0), seed=0, holdout=0.2)
    return memory


@pytest.fixture
def lava_memory(lava_fitted):
    """A copy of the lava-fitted memory (tests change its contents)."""
    return copy.deepcopy(lava_fitted)


def append_in_pieces(memory, data: PhobiaDataset, sizes=(1, 4, 9, 2), score=None) -> None:
    start, turn = 0, 0
    while start < len(data):
        stop = start + sizes[turn % len(sizes)]
        memory.append(data.obs[start:stop], data.labels[start:stop])
        if score is not None:
            memory.fear(score)
        start, turn = stop, turn + 1


@pytest.mark.parametrize(
    "config",
    [{"update_steps": 2}, {"balance": "none"}, {"mode": "static"},
     {"mode": "static", "focus_sigma": 1.0, "normalize": False}],
    ids=["update-steps", "no-balance", "static", "static-unnormalised"],
)  # fmt: skip
def test_appending_in_pieces_equals_writing_at_once(phobia, config):
    # The default config, and a separate projection, are checked by check_backend
    # (tests/test_memory.py): here the configs it does not run, against a write.
    train, heldout = phobia
    whole = create("hopfield", **FAST, **config)
    whole.fit(train, seed=0, heldout=heldout)
    pieces = copy.deepcopy(whole)
    lopsided = heldout.subset(np.concatenate([np.flatnonzero(heldout.labels == 1)[:40],
                                              np.flatnonzero(heldout.labels == 0)[:5]]))  # fmt: skip
    pieces.write(train.subset(np.arange(20)))
    rest = train.subset(np.arange(20, len(train)))
    append_in_pieces(pieces, rest, score=heldout.obs[:3])
    append_in_pieces(pieces, lopsided)  # changes the class counts, with no score in between
    everything = PhobiaDataset(np.concatenate([train.obs, lopsided.obs]),
                               np.concatenate([train.labels, lopsided.labels]))  # fmt: skip
    whole.write(everything)
    assert pieces.size == whole.size == len(everything)
    np.testing.assert_allclose(pieces.fear(heldout.obs), whole.fear(heldout.obs), atol=2e-6)
    torch.testing.assert_close(pieces.keys_t, whole.keys_t)
    assert torch.equal(pieces.avoid, whole.avoid) and torch.equal(pieces.bias, whole.bias)


def test_the_class_term_is_refreshed_once_after_appends_and_before_a_checkpoint(tmp_path, lava_memory):
    memory = lava_memory
    n_avoid, n_other = int(memory.avoid.sum()), int((memory.avoid == 0).sum())
    ball = collect(8, hazards=("ball",), seed=1)
    views = ball.obs[ball.labels == 1]
    memory.append(views, np.ones(len(views), dtype=np.int64))
    assert memory._bias_stale  # an append only marks the term stale: no O(N) work
    memory.save(tmp_path / "hopfield.safetensors")  # the checkpoint holds the refreshed term
    assert not memory._bias_stale
    expected = torch.where(memory.avoid > 0, -np.log(n_avoid + len(views)), -np.log(n_other)).float()
    torch.testing.assert_close(memory.bias, expected)
    loaded = fir_memory.load(tmp_path / "hopfield.safetensors")
    assert torch.equal(loaded.bias, memory.bias)
    assert np.array_equal(loaded.fear(ball.obs), memory.fear(ball.obs))


def test_appends_go_into_spare_capacity_without_moving_the_stored_patterns(lava_memory):
    memory = lava_memory
    views = collect(8, hazards=("ball",), seed=3)
    stored = memory.size
    memory.append(views.obs[:1], views.labels[:1])  # the first append moves into a growable store
    keys = memory.keys_t
    for row in range(1, 6):
        memory.append(views.obs[row : row + 1], views.labels[row : row + 1])
        assert memory.keys_t.data_ptr() == keys.data_ptr()  # written in place, nothing copied
    assert memory.keys_t.shape == (keys.shape[0], stored + 6) and memory.keys_t.stride(1) == 1
    assert torch.equal(memory.keys_t[:, : keys.shape[1]], keys)


def test_ball_examples_appended_to_a_lava_memory_raise_its_accuracy_on_ball_views(lava_memory):
    ball, ball_heldout = collect(32, hazards=("ball",), seed=1), collect(128, hazards=("ball",), seed=2)
    before = lava_memory.accuracy(ball_heldout)
    lava_memory.append(ball.obs, ball.labels)
    after = lava_memory.accuracy(ball_heldout)
    assert after >= before + 0.08, (before, after)  # measured: 0.52 -> 0.69 (seeds 1, 2: +0.07, +0.14)


def test_a_cleared_memory_learns_from_appends_alone(phobia, lava_memory):
    train, heldout = phobia
    lava_memory.clear()
    assert lava_memory.size == 0 and not lava_memory.fear(heldout.obs).any()
    for start in range(0, len(train), 8):
        lava_memory.append(train.obs[start : start + 8], train.labels[start : start + 8])
    accuracy = lava_memory.accuracy(heldout)
    assert accuracy >= 0.7, accuracy  # measured: 0.81 (projection fitted on lava only)


def test_an_untrained_memory_cleared_learns_from_appends_alone(phobia):
    # The Intrinsic Fear baseline: no phobia examples ever, a random projection.
    train, heldout = phobia
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        memory = create("hopfield")
    memory.clear()
    for start in range(0, len(train), 8):
        memory.append(train.obs[start : start + 8], train.labels[start : start + 8])
    accuracy = memory.accuracy(heldout)
    assert accuracy >= 0.56, accuracy  # measured: 0.615 (0.61-0.66 over seeds 0-4); chance 0.5
