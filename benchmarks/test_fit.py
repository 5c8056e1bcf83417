"""Seconds to fit 64 shots per class, every backend."""

from __future__ import annotations

import statistics

import pytest

import fir_memory
from fir_memory.registry import backend_names

from .conftest import record


@pytest.mark.parametrize("name", backend_names())
def test_fit_seconds(name, phobia_pair, benchmark):
    seconds = []

    def fit(seed: int) -> None:
        report = fir_memory.create(name).fit(phobia_pair[0], seed=seed, heldout=phobia_pair[1])
        seconds.append(report.seconds)  # fitting alone, without the report's accuracies

    seeds = iter(range(100))
    benchmark.pedantic(fit, setup=lambda: ((next(seeds),), {}), rounds=3)
    record("fitting: seconds for 64 shots per class (median of 3 seeds)", name, statistics.median(seconds))
