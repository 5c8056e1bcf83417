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
    for seed in range(3):
        memory = fir_memory.create(name)
        report = memory.fit(phobia_pair[0], seed=seed, heldout=phobia_pair[1])
        seconds.append(report.seconds)
    record("fitting: seconds for 64 shots per class (median of 3 seeds)", name, statistics.median(seconds))
    benchmark.pedantic(lambda: None, rounds=1)
