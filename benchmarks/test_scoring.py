"""Scoring against its limit: fear on a batch, against encoding plus one matrix product and softmax."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest
import torch

import fir_memory
from fir_memory.registry import backend_names

from .conftest import paired_seconds, record, synthetic_views

BATCHES = (8, 256, 4096)
MEMORIES = (128, 4096, 65536)
TARGETS = {"ntm": 3.0}
DEFAULT_TARGET = 2.0
BACKENDS = [name for name in backend_names() if name != "oracle"]
FAST_FIT = {
    "hopfield": {"episodes": 20},
    "nam": {"episodes": 20, "calibration_episodes": 0},
    "ntm": {"episodes": 20},
}
"""Training is irrelevant to the cost of a score; a short fit keeps the suite quick."""


@pytest.fixture(scope="module")
def stored():
    return {size: synthetic_views(size, seed=1) for size in MEMORIES + (1_000_000,)}


@pytest.fixture(scope="module")
def queries():
    return {batch: synthetic_views(batch, seed=2).obs for batch in BATCHES}


def memory_with(name: str, data, phobia_pair):
    memory = fir_memory.create(name, **FAST_FIT.get(name, {}))
    memory.fear_cache.capacity = 0  # the same queries again and again: measure the scoring, not the cache
    memory.fit(phobia_pair[0], heldout=phobia_pair[1])
    memory.write(data)
    return memory


def bare_work(memory, size: int):
    """Encoding plus one (B, F) x (F, N) product and a softmax over N: what no memory can skip."""
    keys = torch.rand(size, memory.encoder.feature_dim)
    encoder = memory.encoder

    def run(obs):
        features = encoder.encode(torch.from_numpy(obs))
        return torch.softmax(features @ keys.T, dim=1)

    return run


@pytest.mark.parametrize("size", MEMORIES + (1_000_000,))
@pytest.mark.parametrize("name", BACKENDS)
def test_scoring_ratio(name, size, stored, queries, phobia_pair, benchmark):
    if size == 1_000_000 and name != "knn":
        pytest.skip("the 1,000,000-example memory is measured for kNN only")
    memory = memory_with(name, stored[size], phobia_pair)
    bare = bare_work(memory, size)
    target = TARGETS.get(name, DEFAULT_TARGET)
    for batch in BATCHES:
        if size == 1_000_000 and batch == 4096:
            continue  # a (4096, 1,000,000) float matrix of the bare work alone is 16 GB
        obs = queries[batch]
        ours, baseline = paired_seconds(partial(memory.fear, obs), partial(bare, obs), budget=1.5)
        ratio = ours / baseline
        record(
            "scoring: fear / (encode + matmul + softmax)",
            f"{name} B={batch} N={size:,}",
            ratio,
            f"<= {target:g}x",
            ratio <= target,
            f"{ours * 1e3:.3f} ms vs {baseline * 1e3:.3f} ms",
        )
    benchmark.extra_info["backend"] = name
    benchmark.pedantic(memory.fear, args=(queries[8],), rounds=20, warmup_rounds=2)
    assert np.isfinite(memory.fear(queries[8])).all()
