"""The kNN fear memory: the contract, exactness of the vote, accuracy on phobia data."""

import numpy as np
import pytest
import torch

import fir_memory
from fir_memory import ConfigError, PhobiaDataset
from fir_memory.minigrid.collection import collect_with_heldout, labelled
from fir_memory.testing import parametrize_backend_checks


@parametrize_backend_checks(
    "knn",
    configs=[
        {},  # one-hot views, stored bit-packed
        {"focus_sigma": 1.0},
        {"k": 7, "kernel": "gaussian", "bandwidth": 3.0},
        {"metric": "cosine", "channels": "all"},
        {"encoder": "vector"},
        {"encoder": "vector", "standardize": False, "kernel": "uniform"},  # raw vectors
    ],
)
def test_the_backend_keeps_the_contract(check):
    check()  # one test per config and contract point: knn-create ... knn[encoder=vector,...]-clear


def vector_memory(keys, labels, **config):
    """A kNN memory of vectors taken as they are (no standardisation, hence no feature weights)."""
    memory = fir_memory.create("knn", encoder="vector", standardize=False, **config)
    data = PhobiaDataset(np.asarray(keys, dtype=np.float32), np.asarray(labels))
    memory.fit(data, heldout=data)
    return memory


def test_the_vote_matches_a_hand_computation():
    keys = [[0.0, 0.0], [1.0, 0.0], [0.0, 2.0], [5.0, 5.0]]
    memory = vector_memory(keys, [1, 0, 1, 0], k=3, delta=0.5)
    query = np.array([0.0, 0.5])
    squared = np.array([0.25, 1.25, 2.25])  # the three nearest: keys 0, 1, 2
    weights = 1 / (squared + 0.5)
    expected = (weights[0] + weights[2]) / weights.sum()
    assert memory.fear(query) == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize(
    ("kernel", "expected"),
    [
        ("uniform", 2 / 3),
        ("gaussian", (np.exp(-0.25) + np.exp(-2.25)) / np.exp(-np.array([0.25, 1.25, 2.25])).sum()),
    ],
)
def test_other_kernels(kernel, expected):
    memory = vector_memory([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0], [5.0, 5.0]], [1, 0, 1, 0], k=3, kernel=kernel)
    assert memory.fear(np.array([0.0, 0.5])) == pytest.approx(expected, rel=1e-6)


def test_cosine_metric_ignores_length():
    memory = vector_memory([[1.0, 0.0], [0.0, 1.0]], [1, 0], k=1, metric="cosine")
    assert memory.fear(np.array([10.0, 0.1])) == pytest.approx(1.0)
    assert memory.fear(np.array([0.1, 10.0])) == pytest.approx(0.0)


def test_k_larger_than_the_memory_uses_every_example():
    with pytest.warns(fir_memory.FitWarning, match="'knn' fears all 2 training examples alike"):
        memory = vector_memory([[0.0], [1.0]], [1, 0], k=50, kernel="uniform")  # every vote is both
    assert memory.fear(np.array([0.2])) == pytest.approx(0.5)


def test_one_hot_views_are_stored_bit_packed_and_searched_exactly(phobia):
    data, heldout = phobia
    packed, dense = fir_memory.create("knn", k=7), fir_memory.create("knn", k=7, channels="all")
    packed.fit(data, heldout=heldout)
    assert packed.binary and packed.packed.shape == (len(packed.values), 68) and len(packed.keys) == 0
    stored = packed.encoder.encode(packed.encoder.batch(data.obs)[0])
    queries = packed.encoder.encode(packed.encoder.batch(heldout.obs[:16])[0])
    distance, index = packed.neighbours(queries)
    brute = torch.cdist(queries, stored) ** 2
    assert torch.equal(distance, torch.sort(brute, dim=1).values[:, :7].round())
    assert torch.equal(brute.gather(1, index).round(), distance)
    assert dense.binary  # all three channels are one-hot too
    assert fir_memory.create("knn", metric="cosine").binary is False


def test_focus_lifts_heldout_accuracy_to_at_least_095(phobia):
    data, heldout = phobia
    report = fir_memory.create("knn", focus_sigma=1.0).fit(data, seed=0, heldout=heldout)
    assert report.heldout_accuracy >= 0.95


def test_without_focus_the_view_layout_dominates_but_it_beats_chance(phobia):
    data, heldout = phobia
    report = fir_memory.create("knn").fit(data, seed=0, heldout=heldout)
    assert 0.6 <= report.heldout_accuracy < 0.9


def test_focus_transfers_to_the_other_environments(phobia):
    memory = fir_memory.create("knn", focus_sigma=1.0)
    memory.fit(phobia[0], heldout=phobia[1])
    for env_id in ("MiniGrid-LavaGapS7-v0", "MiniGrid-Dynamic-Obstacles-6x6-v0"):
        assert memory.balanced_accuracy(labelled(env_id, 200, seed=1)) >= 0.95


@pytest.mark.parametrize(
    ("config", "field"),
    [({"k": 0}, "k"), ({"kernel": "epanechnikov"}, "kernel"), ({"metric": "l1"}, "metric"),
     ({"delta": 0.0}, "delta"), ({"bandwidth": -1.0}, "bandwidth"), ({"focus_sigma": 0.0}, "focus_sigma")],
)  # fmt: skip
def test_bad_config_names_the_field(config, field):
    with pytest.raises(ConfigError) as caught:
        fir_memory.create("knn", **config)
    assert caught.value.field == field


def test_the_entry_point_is_installed():
    record = next(info for info in fir_memory.list_backends() if info.name == "knn")
    assert record.distribution == "fir-memory-knn"
    assert record.value == "fir_memory_knn.memory:KNNMemory"


def test_pack_and_unpack_round_trip():
    from fir_memory_knn.search import pack_bits, unpack_bits

    bits = torch.randint(0, 2, (5, 21)).float()
    packed = pack_bits(bits)
    assert packed.dtype == torch.uint8 and packed.shape == (5, 3)
    assert torch.equal(unpack_bits(packed)[:, :21].float(), bits)
    assert unpack_bits(packed)[:, 21:].sum() == 0


@pytest.mark.parametrize("rows", [100, 4096 * 2 + 37])
def test_binary_search_equals_brute_force_also_across_chunks_and_uneven_rows(rows):
    from fir_memory_knn.search import BinaryIndex, DenseIndex

    generator = torch.Generator().manual_seed(rows)
    stored = (torch.rand(rows, 70, generator=generator) < 0.3).float()  # uneven numbers of ones
    queries = (torch.rand(9, 70, generator=generator) < 0.3).float()
    distance, index = BinaryIndex.from_features(stored).search(queries, 6)
    dense_distance, _ = DenseIndex(stored).search(queries, 6)
    brute = ((queries[:, None, :] - stored[None, :, :]) ** 2).sum(-1)
    assert torch.equal(distance, torch.sort(brute, dim=1).values[:, :6])
    assert torch.equal(dense_distance.round(), distance)
    assert torch.equal(brute.gather(1, index), distance)


@pytest.mark.parametrize("rows", [100, 4096 + 37])  # one block of BinaryIndex's and two
@pytest.mark.parametrize("batch", [16, 40])  # below and from INT8_BATCH on: float32 and int8 products
@pytest.mark.parametrize("fixed_ones", [False, True])
def test_binary_searches_rank_ties_in_stored_order_also_after_an_extend(rows, batch, fixed_ones):
    # Few features and few ones: most distances tie, so the neighbours chosen at the k-th
    # distance, and their order, show the tie rule: the earlier-stored row first, in every
    # binary index, as a stable sort of the brute-force distances has them.
    from fir_memory_knn import search

    assert 16 < search.INT8_BATCH <= 40
    generator = torch.Generator().manual_seed(rows + batch)
    stored = (torch.rand(rows, 12, generator=generator) < 0.2).float()
    if fixed_ones:  # a one-hot in each of 3 blocks of 4 features, as an encoder of cells gives
        hot = torch.randint(0, 4, (batch, 3), generator=generator) + torch.tensor([0, 4, 8])
        queries = torch.zeros(batch, 12).scatter_(1, hot, 1.0)
    else:
        queries = (torch.rand(batch, 12, generator=generator) < 0.2).float()
    labels = torch.randint(0, 2, (rows,), generator=generator)
    brute = ((queries[:, None, :] - stored[None, :, :]) ** 2).sum(-1)
    expected = torch.sort(brute, dim=1, stable=True)
    ones = 3 if fixed_ones else None
    small = search.SmallBinaryIndex(stored[:50], labels[:50], ones)
    small.extend(stored[50:], labels[50:])
    packed = search.BinaryIndex.from_features(stored)
    grown = search.BinaryIndex.from_features(stored[:50])
    grown.extend(packed.packed, packed.popcounts)
    indexes = [search.SmallBinaryIndex(stored, labels, ones), small, packed, grown]
    for index in indexes:
        distance, order = index.search(queries, 7)
        assert torch.equal(distance, expected.values[:, :7]) and torch.equal(order, expected.indices[:, :7])
    for index in indexes[:2]:  # the small index's keys hold each row's label as well
        _, got = index.labelled_neighbours(queries, 7)
        assert np.array_equal(got, labels.numpy()[expected.indices[:, :7]])


@pytest.mark.parametrize("query_ones", [767, 768])  # the most folded into the keys, and one more
@pytest.mark.parametrize("batch", [4, 40])  # float32 and int8 products
def test_the_small_index_is_exact_up_to_its_largest_keys(query_ones, batch):
    # 8,192 rows of 256 ones and queries of 767 ones make keys up to 2^24 - 1, the largest
    # float32 holds exactly; with 768 ones a query's count is no longer folded into the keys.
    from fir_memory_knn import search

    generator = torch.Generator().manual_seed(query_ones + batch)
    width = 1100
    stored = torch.zeros(search.SMALL_ROWS, width)
    stored.scatter_(1, torch.rand(search.SMALL_ROWS, width, generator=generator).argsort(1)[:, :256], 1.0)
    queries = torch.zeros(batch, width)
    queries.scatter_(1, torch.rand(batch, width, generator=generator).argsort(1)[:, :query_ones], 1.0)
    labels = torch.randint(0, 2, (search.SMALL_ROWS,), generator=generator)
    index = search.SmallBinaryIndex(stored, labels, query_ones)
    assert (index.query_ones is None) == (query_ones == 768)
    expected = torch.sort(torch.cdist(queries, stored).square().round(), dim=1, stable=True)
    distance, rows = index.search(queries, 5)
    assert torch.equal(distance, expected.values[:, :5]) and torch.equal(rows, expected.indices[:, :5])
    with pytest.raises(ValueError, match="at most 8192 rows"):
        index.extend(stored[:1], labels[:1])
    with pytest.raises(ValueError, match="more than 256 ones"):
        search.SmallBinaryIndex(torch.ones(2, 300), torch.zeros(2))


def test_the_small_index_searches_as_well_without_int8_products(monkeypatch):
    # Where torch has no int8 product (a build or a device without it), the float32 one serves.
    from fir_memory_knn import search

    generator = torch.Generator().manual_seed(3)
    stored = (torch.rand(300, 12, generator=generator) < 0.2).float()
    queries = (torch.rand(64, 12, generator=generator) < 0.2).float()
    labels = torch.randint(0, 2, (300,), generator=generator)
    with_int8 = search.SmallBinaryIndex(stored, labels)
    monkeypatch.setattr(search, "_int8_product_works", lambda device: False)
    without = search.SmallBinaryIndex(stored, labels)
    assert without.int8_columns is None
    for got, want in zip(without.search(queries, 5), with_int8.search(queries, 5), strict=True):
        assert torch.equal(got, want)


def test_binary_index_refuses_what_it_cannot_hold_exactly():
    from fir_memory_knn.search import BinaryIndex

    with pytest.raises(ValueError, match="0/1"):
        BinaryIndex.from_features(torch.tensor([[0.5, 1.0]]))
    with pytest.raises(ValueError, match="256"):
        BinaryIndex.from_features(torch.ones(1, 300))


def test_kneighbors_reports_exact_matches_first(phobia):
    data, _ = phobia
    memory = fir_memory.create("knn")
    memory.fit(data, heldout=data)
    distance, index = memory.kneighbors(data.obs[:4], k=3)
    assert distance.shape == (4, 3) and (distance[:, 0] == 0).all()
    assert (np.diff(distance, axis=1) >= 0).all()
    assert (memory.values[index[:, 0]].numpy() == data.labels[:4]).all()


def test_write_replaces_the_stored_examples(phobia):
    data, heldout = phobia
    memory = fir_memory.create("knn", focus_sigma=1.0)
    memory.fit(data.subset(np.arange(10)), heldout=heldout)
    small = memory.accuracy(heldout)
    memory.write(data)
    assert len(memory.values) == len(data)
    assert memory.accuracy(heldout) >= small and memory.accuracy(heldout) >= 0.95


@pytest.mark.parametrize("batch", [8, 64])  # the float32 and the int8 product
def test_binary_fear_is_the_inverse_distance_vote_of_the_neighbours(phobia, batch):
    data, heldout = phobia
    memory = fir_memory.create("knn", k=5, delta=0.25)
    memory.fit(data, heldout=heldout)
    views = heldout.obs[:batch]
    distance, index = memory.kneighbors(views)
    encoded = memory.encoder.encode(memory.encoder.batch(views)[0]).numpy()
    stored = memory.encoder.encode(memory.encoder.batch(data.obs)[0]).numpy()
    brute = ((encoded[:, None, :] - stored[index]) ** 2).sum(-1)
    assert np.array_equal(distance, brute)  # exact distances, the query's ones counted in
    weights = 1.0 / (brute + 0.25)
    expected = (weights * data.labels[index]).sum(1) / weights.sum(1)
    assert np.allclose(memory.fear(views), expected, atol=1e-6)


@pytest.mark.parametrize("kernel", ["inverse", "uniform", "gaussian"])
def test_a_views_fear_does_not_depend_on_its_batch_or_the_index_that_serves_it(phobia, kernel, monkeypatch):
    # Batches of 1 and 64 go through the unpacked rows (on one view in float32, on 64 in
    # int8), larger ones through the bit-packed rows; with ties in stored order all find
    # the same neighbours in the same order, so the fear is the same bit for bit.
    from fir_memory_knn import memory as knn_memory

    data, heldout = phobia
    memory = fir_memory.create("knn", kernel=kernel, bandwidth=2.0)
    memory.fit(data, heldout=heldout)
    memory.fear_cache.capacity = 0
    monkeypatch.setattr(knn_memory, "SMALL_WORK", 64 * memory.size)
    views = np.concatenate([heldout.obs] * (4096 // len(heldout) + 1))[:4096]
    features = memory.encoder.encode(memory.encoder.batch(views)[0])
    assert type(memory.index(64)).__name__ == "SmallBinaryIndex"
    assert type(memory.index(65)).__name__ == "BinaryIndex"
    whole = memory.fear(views)
    for size in (1, 64):
        parts = np.concatenate([memory.fear(views[i : i + size]) for i in range(0, 256, size)])
        assert np.array_equal(parts, whole[:256])
    small, packed = memory.index(1), memory.index(65)
    for got, want in zip(small.search(features[:64], 5), packed.search(features[:64], 5), strict=True):
        assert torch.equal(got, want)


@pytest.mark.parametrize("kernel", ["inverse", "uniform", "gaussian"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_the_numpy_vote_on_the_cpu_is_the_torch_vote(phobia, kernel, dtype):
    # The CPU looks the kernel's weights up by integer distance, in numpy; other devices
    # compute them in torch. The weights are equal; the sums may round otherwise.
    data, heldout = phobia
    memory = fir_memory.create("knn", kernel=kernel, bandwidth=2.0, delta=0.25).to(dtype)
    memory.fit(data, heldout=heldout)
    features = memory.encoder.encode(memory.encoder.batch(heldout.obs)[0]).to(dtype)
    with torch.inference_mode():
        expected = memory._vote(*memory.neighbours(features))
        got = memory.score(features)
        distance = torch.arange(len(memory._weight_table()), dtype=dtype)
        assert torch.equal(torch.from_numpy(memory._weight_table()), memory._kernel(distance))
    assert got.dtype == dtype
    torch.testing.assert_close(got, expected, rtol=1e-6, atol=1e-7)
    assert float(expected.std()) > 0.1  # votes of every kind, not one value throughout


@pytest.mark.parametrize("batch", [8, 64, 4096])  # the float32, int8 and bit-packed searches
def test_the_torch_search_of_other_devices_finds_what_the_numpy_search_finds(phobia, batch, monkeypatch):
    # Off the CPU the keys are ranked by torch.topk and the vote is torch's; run that branch
    # here by saying no tensor is ranked in numpy.
    from fir_memory_knn import memory as knn_memory
    from fir_memory_knn import search

    data, heldout = phobia
    memory = fir_memory.create("knn", kernel="gaussian", bandwidth=2.0)
    memory.fit(data, heldout=heldout)
    monkeypatch.setattr(knn_memory, "SMALL_WORK", 64 * memory.size)
    views = np.concatenate([heldout.obs] * (batch // len(heldout) + 1))[:batch]
    features = memory.encoder.encode(memory.encoder.batch(views)[0])
    with torch.inference_mode():
        expected_neighbours, expected_fear = memory.neighbours(features), memory.score(features)
        monkeypatch.setattr(search, "in_numpy", lambda tensor: False)
        neighbours, fear = memory.neighbours(features), memory.score(features)
    assert all(torch.equal(a, b) for a, b in zip(neighbours, expected_neighbours, strict=True))
    torch.testing.assert_close(fear, expected_fear, rtol=1e-6, atol=1e-7)


def test_loading_a_state_of_the_same_size_in_place_serves_the_loaded_examples(phobia):
    # load_state_dict copies into buffers of the same size in place: the search structures
    # (unpacked rows and labels) built for the old contents must not serve the new ones.
    data, heldout = phobia
    loaded = fir_memory.create("knn")
    loaded.fit(data, heldout=heldout)
    other = fir_memory.create("knn")
    other.fit(data, heldout=heldout)
    rng = np.random.default_rng(0)
    other.write(PhobiaDataset(data.obs[rng.permutation(len(data))], 1 - data.labels))
    for memory in (loaded, other):
        memory.fear_cache.capacity = 0
    views = heldout.obs[:64]
    assert not np.array_equal(loaded.fear(views), other.fear(views))  # the search is built and cached
    loaded.load_state_dict(other.state_dict())
    assert np.array_equal(loaded.fear(views), other.fear(views))
    assert np.array_equal(loaded.fear(views[:1]), other.fear(views[:1]))


@pytest.mark.parametrize("config", [{"focus_sigma": 1.0}, {"metric": "cosine"}], ids=["focus", "cosine"])
def test_the_dense_search_gives_a_view_the_same_fear_in_any_batch(config):
    # Weighted one-hot views are often exactly equally near; a float32 product rounds otherwise for
    # another batch size and so reordered them (one view's fear moved by 0.05 between batches of 1
    # and of 80 on some CPUs, with these 16 shots per class).
    data, heldout = collect_with_heldout(16, heldout_per_class=40, seed=0)
    memory = fir_memory.create("knn", **config)
    memory.fear_cache.capacity = 0
    memory.fit(data, seed=0)
    views = heldout.obs
    whole = memory.fear(views)
    for size in (1, 3, 8):  # a step's few views, as the fear cache's misses come
        parts = np.concatenate(
            [memory.fear(views[start : start + size]) for start in range(0, len(views), size)]
        )
        np.testing.assert_array_equal(parts, whole)
    np.testing.assert_array_equal(memory.fear(views[::-1]), whole[::-1])
