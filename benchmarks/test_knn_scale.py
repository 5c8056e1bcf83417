"""kNN with 1,000,000 stored examples against faiss's exact IndexFlatL2 (and IndexBinaryFlat)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import fir_memory

from .conftest import paired_seconds, record, synthetic_views

faiss = pytest.importorskip(
    "faiss", reason="the kNN-at-scale benchmark compares with faiss-cpu (pip install faiss-cpu)"
)

N = 1_000_000
QUERIES = 256
K = 5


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
    memory = fir_memory.create("knn", k=K, focus_sigma=focus)
    before = rss_bytes()
    memory.write(stored)
    grown = rss_bytes() - before
    encode = memory.encoder.encode
    features = encode(torch.from_numpy(stored.obs)).numpy()
    query_features = encode(torch.from_numpy(queries.obs))
    raw = features.nbytes
    index = faiss.IndexFlatL2(features.shape[1])
    index.add(features)
    del features

    ours, flat = paired_seconds(
        lambda: memory.neighbours(query_features, K),
        lambda: index.search(query_features.numpy(), K),
        budget=8,
    )
    distance, found = memory.neighbours(query_features, K)
    flat_distance, flat_found = index.search(query_features.numpy(), K)
    same_distances = bool(np.array_equal(distance.numpy(), flat_distance))
    same_sets = float(np.mean([set(a) == set(b) for a, b in zip(found.numpy(), flat_found, strict=True)]))
    label = "one-hot (bit-packed)" if focus is None else "focus_sigma=1.0 (float32)"
    target = 0.6 if focus is None else 1.5
    record("kNN at 1,000,000: search time / faiss IndexFlatL2", label, ours / flat, f"<= {target:g}x",
           ours / flat <= target, f"{ours:.2f} s vs {flat:.2f} s for {QUERIES} queries; same distances: {same_distances}, "
           f"same index sets: {same_sets:.0%} (the rest differ only among ties)")  # fmt: skip
    stored_bytes = sum(t.numel() * t.element_size() for t in memory.state_dict().values())
    memory_target = 1 / 8 if focus is None else None
    record("kNN at 1,000,000: stored bytes / raw float32 features", label, stored_bytes / raw,
           "<= 0.125" if memory_target else "", (stored_bytes / raw <= memory_target) if memory_target else None,
           f"{stored_bytes / 2**20:.0f} MiB vs {raw / 2**20:.0f} MiB; process grew {grown / 2**20:.0f} MiB")  # fmt: skip
    assert same_distances

    if focus is None:
        bits = np.packbits(encode(torch.from_numpy(stored.obs)).numpy().astype(np.uint8), axis=1)
        binary = faiss.IndexBinaryFlat(bits.shape[1] * 8)
        binary.add(bits)
        query_bits = np.packbits(query_features.numpy().astype(np.uint8), axis=1)
        ours, packed = paired_seconds(
            lambda: memory.neighbours(query_features, K), lambda: binary.search(query_bits, K), budget=8
        )
        record("kNN at 1,000,000: search time / faiss IndexBinaryFlat", label, ours / packed, "", None,
               f"{ours:.2f} s vs {packed:.2f} s")  # fmt: skip
    benchmark.pedantic(memory.neighbours, args=(query_features, K), rounds=1)
