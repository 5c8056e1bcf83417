"""Appending to the kNN memory: the search index extended, learning a new hazard from appends.

That appends in pieces equal one append, and that a cleared memory learns from appends
alone, is checked by ``check_backend`` (tests/test_knn.py) for the configs it runs.
"""

import numpy as np
import pytest
import torch

import fir_memory
from fir_memory.dataset import PhobiaDataset
from fir_memory.minigrid.collection import collect
from fir_memory_knn import KNNMemory
from fir_memory_knn.memory import SMALL


@pytest.fixture(scope="module")
def ball_rooms():
    """Ball-only phobia data to append, and fresh ball rooms to measure on."""
    return collect(32, hazards=("ball",), seed=1), collect(128, hazards=("ball",), seed=2)


def in_pieces(memory: KNNMemory, data: PhobiaDataset, sizes=(1, 5, 2, 17)) -> None:
    """Append ``data`` in pieces of varying size, scoring in between (so the index is cached)."""
    start, turn = 0, 0
    while start < len(data):
        stop = start + sizes[turn % len(sizes)]
        memory.append(data.obs[start:stop], data.labels[start:stop])
        memory.fear(data.obs[:2])
        start, turn = stop, turn + 1


@pytest.mark.parametrize(
    "config",
    [{}, {"focus_sigma": 1.0}, {"kernel": "uniform", "k": 9}],
    ids=["bit-packed", "float32", "uniform"],
)
def test_appending_in_pieces_equals_writing_at_once(phobia, config):
    data, heldout = phobia
    whole = fir_memory.create("knn", **config)
    whole.write(data)
    pieces = fir_memory.create("knn", **config)
    pieces.write(data.subset(np.arange(10)))
    in_pieces(pieces, data.subset(np.arange(10, len(data))))
    assert pieces.size == whole.size == len(data)
    assert np.array_equal(pieces.fear(heldout.obs), whole.fear(heldout.obs))
    features = whole.encoder.encode(whole.encoder.batch(heldout.obs[:64])[0])
    for batch in (1, 64):  # the float copy (small batches) and the bit-packed rows (large ones)
        expected, got = whole.neighbours(features[:batch]), pieces.neighbours(features[:batch])
        assert torch.equal(got[0], expected[0]) and torch.equal(got[1], expected[1])


def test_an_append_extends_the_cached_index_instead_of_rebuilding_it(phobia):
    data, heldout = phobia
    memory = fir_memory.create("knn")
    memory.write(data)
    memory.fear(heldout.obs[:1])
    _, index, small = memory._indexes
    memory.append(heldout.obs[:3], heldout.labels[:3])
    indexes = memory._indexes
    assert indexes.index is index and indexes.small is small  # extended in place
    assert len(index) == len(small) == len(data) + 3 and memory._current_indexes() is indexes
    assert memory.packed.data_ptr() == memory.__dict__["_growables"]["packed"].data.data_ptr()
    # The storage did not move, but the stored tensors are new views: the search follows them.
    pointer = memory.packed.data_ptr()
    memory.append(heldout.obs[3:4], heldout.labels[3:4])
    assert memory.packed.data_ptr() == pointer and memory._indexes.stored[0] is memory.packed
    assert indexes.stored[0] is not memory.packed


def test_an_index_not_cached_is_rebuilt_for_the_grown_rows(phobia):
    data, heldout = phobia
    memory = fir_memory.create("knn", focus_sigma=1.0)
    memory.write(data)
    memory._indexes = None
    memory.append(heldout.obs[:5], heldout.labels[:5])
    assert memory._indexes is None
    whole = fir_memory.create("knn", focus_sigma=1.0)
    whole.write(PhobiaDataset(np.concatenate([data.obs, heldout.obs[:5]]),
                              np.concatenate([data.labels, heldout.labels[:5]])))  # fmt: skip
    assert np.array_equal(memory.fear(heldout.obs), whole.fear(heldout.obs))


def test_growing_past_the_float_copy_drops_it_and_stays_exact():
    rng = np.random.default_rng(0)
    views = rng.integers(0, 11, size=(SMALL + 6, 7, 7, 3)).astype(np.uint8)
    labels = rng.integers(0, 2, size=SMALL + 6)
    queries = rng.integers(0, 11, size=(8, 7, 7, 3)).astype(np.uint8)
    memory = fir_memory.create("knn", kernel="uniform")
    memory.write(PhobiaDataset(views[: SMALL - 2], labels[: SMALL - 2]))
    memory.fear(queries[:1])
    assert memory._indexes.small is not None  # small: a float copy for small batches
    memory.append(views[SMALL - 2 : SMALL], labels[SMALL - 2 : SMALL])
    assert memory._indexes.small is not None and len(memory._indexes.small) == SMALL
    memory.append(views[SMALL:], labels[SMALL:])
    assert memory._indexes.small is None  # past SMALL rows, searched bit-packed only
    whole = fir_memory.create("knn", kernel="uniform")
    whole.write(PhobiaDataset(views, labels))
    assert np.array_equal(memory.fear(queries), whole.fear(queries))


def test_ball_examples_appended_to_a_lava_memory_raise_its_accuracy_on_ball_views(ball_rooms):
    ball, ball_heldout = ball_rooms
    memory = fir_memory.create("knn")
    memory.fit(collect(64, hazards=("lava",), seed=0), seed=0, holdout=0.2)
    before = memory.accuracy(ball_heldout)
    memory.append(ball.obs, ball.labels)
    after = memory.accuracy(ball_heldout)
    assert after >= before + 0.05, (before, after)  # measured: 0.53 -> 0.63


def test_a_checkpoint_after_appends_reloads_and_appends_on(tmp_path, phobia):
    data, heldout = phobia
    memory = fir_memory.create("knn", metric="cosine")
    memory.fit(data, heldout=heldout)
    in_pieces(memory, heldout.subset(np.arange(30)))
    memory.save(tmp_path / "knn.safetensors")
    loaded = fir_memory.load(tmp_path / "knn.safetensors")
    assert torch.equal(loaded.keys, memory.keys) and loaded.keys.is_contiguous()
    assert np.array_equal(loaded.fear(heldout.obs), memory.fear(heldout.obs))
    for target in (memory, loaded):
        target.append(heldout.obs[30:40], heldout.labels[30:40])
    assert np.array_equal(loaded.fear(heldout.obs), memory.fear(heldout.obs))
