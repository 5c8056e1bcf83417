"""Writes: single-example appends into memories of 1,000, 100,000 and 1,000,000 stored examples.

A memory that keeps learning while an agent trains (fear from experience) appends
a few views at a time to contents of any size, so a write must cost the same
however many examples are stored. Each test fills a memory of N examples and one
of 1,000 (by appending large blocks of synthetic views to a cleared memory: the
parameters are as initialised, which does not change what a write costs), then
appends single views to the two alternately, and records the ratio of their
per-write times (the target: flat, within 2x) with the writes per second of each
beside it. The 1,000,000-example memories are marked slow.

For hopfield an append leaves the class term of every stored pattern to be
recomputed, once, by the next score (O(N), beside that score's own O(B N)
product); the last figure is what that costs: a score right after an append
against a score without one.
"""

from __future__ import annotations

import itertools
from functools import partial

import pytest
import torch

import fir_memory
from fir_memory.registry import backend_names

from .conftest import paired_seconds, record, synthetic_views

SMALL = 1_000
BLOCK = 65_536
ROUNDS = 300
"""Single appends timed per memory (so the memory of 1,000 grows by at most a third while timed)."""
TARGET = 2.0
BACKENDS = [name for name in backend_names() if name != "oracle"]
SIZES = [100_000, pytest.param(1_000_000, marks=pytest.mark.slow)]


@pytest.fixture(scope="module")
def views():
    return synthetic_views(1_000_000, seed=5)


@pytest.fixture(scope="module")
def singles():
    return synthetic_views(512, seed=6)


def filled(name: str, size: int, views) -> fir_memory.FearMemory:
    """A cleared memory of backend ``name`` given ``size`` examples through large appends."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        memory = fir_memory.create(name)
    memory.fear_cache.capacity = 0  # repeated queries measure the scoring, not the cache
    memory.clear()
    for start in range(0, size, BLOCK):
        stop = min(start + BLOCK, size)
        memory.append(views.obs[start:stop], views.labels[start:stop])
    memory.fear(views.obs[:1])  # settle whatever is lazy (the first score after appends)
    assert memory.size == size  # NAM counts the writes: its matrix is (2, key_dim) whatever N
    return memory


def one_at_a_time(memory: fir_memory.FearMemory, singles):
    """A function that appends the next single view (cycling through ``singles``) to ``memory``."""
    order = itertools.cycle(range(len(singles)))

    def append() -> None:
        index = next(order)
        memory.append(singles.obs[index], int(singles.labels[index]))

    return append


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("name", BACKENDS)
def test_write_cost_does_not_grow_with_the_memory(name, size, views, singles, benchmark):
    small, large = filled(name, SMALL, views), filled(name, size, views)
    small_seconds, large_seconds = paired_seconds(
        one_at_a_time(small, singles), one_at_a_time(large, singles), budget=0.0, min_rounds=ROUNDS
    )
    ratio = large_seconds / small_seconds
    record(
        "writes: seconds per single-example append at N / at N=1,000 (side by side)",
        f"{name} N={size:,}",
        ratio,
        f"<= {TARGET:g}x",
        ratio <= TARGET,
        f"{large_seconds * 1e6:.0f} vs {small_seconds * 1e6:.0f} us a write: "
        f"{1 / large_seconds:,.0f} vs {1 / small_seconds:,.0f} writes/s",
    )
    benchmark.extra_info.update(backend=name, stored=size)
    benchmark.pedantic(one_at_a_time(large, singles), rounds=50, warmup_rounds=2)
    assert large.size >= size


def test_hopfield_score_after_an_append(views, singles, benchmark):
    if "hopfield" not in BACKENDS:
        pytest.skip("the hopfield backend is not installed")
    memory = filled("hopfield", 100_000, views)
    obs = singles.obs[:8]
    append = one_at_a_time(memory, singles)

    def append_then_score() -> None:
        append()
        memory.fear(obs)

    with_append, plain = paired_seconds(append_then_score, partial(memory.fear, obs), budget=1.0)
    record(
        "writes: hopfield fear (B=8, N=100,000) right after an append / without one",
        "hopfield N=100,000",
        with_append / plain,
        note=f"{with_append * 1e3:.2f} ms vs {plain * 1e3:.2f} ms (the append included)",
    )
    benchmark.pedantic(append_then_score, rounds=20)
