"""kNN with 1,000,000 stored examples against faiss's exact IndexFlatL2 (and IndexBinaryFlat)."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest
import torch

import fir_memory

from .conftest import paired_seconds, record, synthetic_views

faiss = pytest.importorskip("faiss", reason="the kNN-at-scale benchmark compares with faiss-cpu")

N = 1_000_000
QUERIES = 256
K = 5
SECTION = "kNN at 1,000,000 stored examples"


@pytest.fixture(scope="module")
def data():
    return synthetic_views(N, seed=3), synthetic_views(QUERIES, seed=4)


def rss_bytes() -> int:
    with open("/proc/self/status") as handle:
        line = next(line for line in handle if line.startswith("VmRSS"))
    return int(line.split()[1]) * 1024


@pytest.mark.parametrize("focus", [None, 1.0], ids=["one-hot", "focus"])
def test_knn_at_scale(data, focus, benchmark):
    stored, queries = data
    faiss.omp_set_num_threads(torch.get_num_threads())
    label = "one-hot, bit-packed" if focus is None else "focus_sigma=1.0, float32"
    memory = fir_memory.create("knn", k=K, focus_sigma=focus)
    before = rss_bytes()
    memory.write(stored)
    grown = rss_bytes() - before
    stored_bytes = sum(t.numel() * t.element_size() for t in memory.state_dict().values())

    features = memory.encoder.encode(torch.from_numpy(stored.obs)).numpy()
    query_features = memory.encoder.encode(torch.from_numpy(queries.obs))
    raw = features.nbytes
    flat = faiss.IndexFlatL2(features.shape[1])
    flat.add(features)
    ours_search = partial(memory.neighbours, query_features, K)
    ours, theirs = paired_seconds(ours_search, partial(flat.search, query_features.numpy(), K), budget=10)
    distance, found = ours_search()
    flat_distance, flat_found = flat.search(query_features.numpy(), K)
    if focus is None:  # integer Hamming distances: bit-for-bit the same
        same = bool(np.array_equal(distance.numpy(), flat_distance))
    else:  # float distances: equal up to rounding, so near-ties may order differently
        same = bool(np.allclose(distance.numpy(), flat_distance, rtol=1e-5, atol=1e-5))
    sets = np.mean([set(a) == set(b) for a, b in zip(found.numpy(), flat_found, strict=True)])
    target = 0.6 if focus is None else 1.5
    note = (
        f"{ours:.2f} s vs {theirs:.2f} s, {QUERIES} queries; same distances {same}, same indices {sets:.0%}"
    )
    record(f"{SECTION}: search time / faiss IndexFlatL2", label, ours / theirs, f"<= {target:g}x",
           ours / theirs <= target, note)  # fmt: skip
    if focus is None:
        mib = 2**20
        note = f"{stored_bytes / mib:.0f} MiB vs {raw / mib:.0f} MiB; the process grew {grown / mib:.0f} MiB"
        record(f"{SECTION}: stored bytes / raw float32", label, stored_bytes / raw, "<= 0.125",
               stored_bytes / raw <= 1 / 8, note)  # fmt: skip
        bits = np.packbits(features.astype(np.uint8), axis=1)
        del features, flat
        binary = faiss.IndexBinaryFlat(bits.shape[1] * 8)
        binary.add(bits)
        query_bits = np.packbits(query_features.numpy().astype(np.uint8), axis=1)
        ours, theirs = paired_seconds(ours_search, partial(binary.search, query_bits, K), budget=10)
        record(f"{SECTION}: search time / faiss IndexBinaryFlat", label, ours / theirs, "", None,
               f"{ours:.2f} s vs {theirs:.2f} s")  # fmt: skip
    benchmark.pedantic(ours_search, rounds=1)
    assert same, "the search must be exact (up to float rounding with the focus encoder)"
