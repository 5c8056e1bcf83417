"""The fear cache: views seen before are looked up, every change to the memory forgets them."""

import os

import numpy as np
import pytest
import torch

import fir_memory
from fir_memory.fear_cache import LARGEST_CACHED_BATCH, FearCache
from fir_memory.minigrid import codes
from fir_memory.minigrid.collection import collect_with_heldout


@pytest.fixture(scope="module")
def pair():
    return collect_with_heldout(16, heldout_per_class=40, seed=0)


def fitted(name: str, pair, **config):
    memory = fir_memory.create(name, **config)
    memory.fit(pair[0], heldout=pair[1])
    return memory


def counting_scores(monkeypatch, memory) -> list[int]:
    """Patch the memory's score to record how many rows each call scores."""
    sizes: list[int] = []
    score = memory.score
    monkeypatch.setattr(memory, "score", lambda features: sizes.append(len(features)) or score(features))
    return sizes


def test_the_cache_returns_the_stored_values_and_scores_only_the_missing_rows():
    cache = FearCache(capacity=10)
    asked: list[list[int]] = []

    def score(rows):
        asked.append(rows)
        return np.array([0.25 * (row + 1) for row in rows], dtype=np.float32)

    first = cache.fear([b"a", b"b"], score)
    second = cache.fear([b"b", b"c", b"a"], score)
    np.testing.assert_array_equal(first, [0.25, 0.5])
    np.testing.assert_array_equal(second, [0.5, 0.5, 0.25])  # "c" was row 1 of its batch
    assert asked == [[0, 1], [1]]
    assert (cache.hits, cache.misses, len(cache)) == (2, 3, 3)
    assert cache.hit_rate == pytest.approx(0.4)
    assert second.dtype == np.float32


def test_a_full_cache_starts_again_and_capacity_0_stores_nothing():
    cache = FearCache(capacity=3)
    ones = lambda rows: np.ones(len(rows), dtype=np.float32)  # noqa: E731
    cache.fear([b"a", b"b", b"c"], ones)
    cache.fear([b"d"], ones)
    assert len(cache) == 1  # emptied to make room
    off = FearCache(capacity=0)
    off.fear([b"a"], ones)
    off.fear([b"a"], ones)
    assert len(off) == 0 and off.misses == 2 and not off.enabled


def test_views_seen_before_are_not_scored_again(pair, monkeypatch):
    memory = fitted("knn", pair)
    views = pair[1].obs[:8]
    sizes = counting_scores(monkeypatch, memory)
    first = memory.fear(views)
    again = memory.fear(views[::-1])
    mixed = memory.fear(np.concatenate([views[:3], pair[1].obs[8:9]]))
    assert sizes == [8, 1]  # the reversed batch was all hits; the mixed one scored its new view
    np.testing.assert_array_equal(again, first[::-1])
    np.testing.assert_array_equal(mixed, memory.fear_of(np.concatenate([views[:3], pair[1].obs[8:9]])))


@pytest.mark.parametrize("name", ["oracle", "knn", "knn[focus_sigma=1.0]", "knn[channels=all]"])
def test_cached_fear_equals_scored_fear(pair, name):
    memory = fitted(name, pair)
    views = pair[1].obs
    for start in range(0, len(views), 8):  # as vector steps would: a few views at a time
        memory.fear(views[start : start + 8])
    looked_up = np.concatenate([memory.fear(views[start : start + 8]) for start in range(0, len(views), 8)])
    assert memory.fear_cache.hits >= len(views)
    np.testing.assert_allclose(looked_up, memory.fear_of(views), rtol=0, atol=1e-6)


def test_the_keys_are_what_the_encoder_reads(pair):
    views = pair[1].obs[:4].copy()
    recoloured = views.copy()
    recoloured[..., 1] = (recoloured[..., 1] + 1) % codes.NUM_COLORS
    objects = fir_memory.create("knn").encoder
    everything = fir_memory.create("knn", channels="all").encoder
    assert objects.cache_keys(views) == objects.cache_keys(recoloured)
    assert everything.cache_keys(views) != everything.cache_keys(recoloured)
    keys, single = objects.cache_keys(views)
    assert not single and len(keys) == 4 and len(set(objects.cache_keys(pair[1].obs)[0])) > 1
    assert objects.cache_keys(views[0]) == ([keys[0]], True)


@pytest.mark.parametrize(
    "form",
    [
        lambda views: views.astype(np.int64),
        lambda views: torch.from_numpy(views),
        lambda views: views.tolist(),
        lambda views: views[..., :2],
    ],
    ids=["int64", "tensor", "list", "wrong shape"],
)
def test_other_forms_of_views_are_scored_without_the_cache(pair, form):
    memory = fitted("knn", pair)
    assert memory.encoder.cache_keys(form(pair[1].obs[:4])) is None


def test_a_bad_view_is_refused_whether_or_not_its_batch_mates_are_cached(pair):
    memory = fitted("knn", pair)
    views = pair[1].obs[:4].copy()
    memory.fear(views)
    views[2, 0, 0, 0] = codes.NUM_OBJECTS  # an object code that does not exist
    with pytest.raises(fir_memory.ObservationError, match="object codes"):
        memory.fear(views)
    assert len(memory.fear_cache) == 4  # the bad view was not cached
    with pytest.raises(fir_memory.ObservationError, match="expects one observation"):
        memory.fear(pair[1].obs[:4], batch=False)
    assert isinstance(memory.fear(pair[1].obs[0], batch=False), float)


def test_vectors_large_batches_and_fear_of_are_always_scored(pair):
    vectors = fir_memory.create("knn", encoder="vector")
    obs = np.random.default_rng(0).normal(size=(40, 3)).astype(np.float32)
    vectors.fit(fir_memory.PhobiaDataset(obs, (obs[:, 0] > 0).astype(int)))
    vectors.fear(obs[:8])
    assert len(vectors.fear_cache) == 0
    memory = fitted("knn", pair)
    many = np.concatenate([pair[1].obs] * (LARGEST_CACHED_BATCH // len(pair[1]) + 1))
    memory.fear(many)
    memory.fear_of(pair[1].obs[:8])
    assert len(memory.fear_cache) == 0


def flip(memory, views):
    """Append ``views`` labelled the opposite of what the memory fears of them."""
    labels = (memory.fear_of(views) < 0.5).astype(int)
    memory.append(np.repeat(views, 20, axis=0), np.repeat(labels, 20))


CHANGES = {
    "append": flip,
    "clear": lambda memory, views: memory.clear(),
    "write": lambda memory, views: memory.write(
        fir_memory.PhobiaDataset(np.repeat(views, 20, axis=0), np.ones(20 * len(views), dtype=int))
    ),
}


@pytest.mark.parametrize("change", sorted(CHANGES))
def test_a_change_to_the_contents_is_seen_at_once(pair, change):
    memory = fitted("knn", pair)
    views = pair[1].obs[:8]
    memory.fear(views)
    CHANGES[change](memory, views)
    np.testing.assert_array_equal(memory.fear(views), memory.fear_of(views))
    assert not np.array_equal(memory.fear(views), fitted("knn", pair).fear(views))


def test_fit_load_casts_and_modes_forget_the_cache(pair, tmp_path):
    memory = fitted("knn", pair)
    views = pair[1].obs[:8]
    other = fir_memory.create("knn")
    other.fit(pair[1], heldout=pair[0])  # fitted on the other half: different fear
    path = os.fspath(tmp_path / "other.safetensors")
    other.save(path)
    for change in (
        lambda: memory.fit(pair[1]),
        lambda: memory.load_state_dict(fir_memory.load(path).state_dict()),
        lambda: memory.double(),
        lambda: memory.train(),
        lambda: memory.eval(),
    ):
        memory.fear(views)
        assert len(memory.fear_cache) == 8
        change()
        assert len(memory.fear_cache) == 0
    np.testing.assert_allclose(memory.fear(views), other.fear_of(views), rtol=0, atol=1e-6)  # float64 now
