"""Longer checks kept out of the default run (``pytest -m slow``): other seeds, the read's cost."""

from __future__ import annotations

import statistics
import time

import pytest
import torch

import fir_memory
from fir_memory.minigrid.collection import collect_with_heldout

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("data_seed", [1, 2])
def test_heldout_accuracy_on_other_data(data_seed):
    train, heldout = collect_with_heldout(64, seed=data_seed)
    for seed in range(3):
        report = fir_memory.create("ntm").fit(train, seed=seed, heldout=heldout)
        assert report.heldout_accuracy >= 0.90, (data_seed, seed)


def test_target_accuracy_across_fit_seeds(phobia):
    train, heldout = phobia
    for seed in range(10):
        report = fir_memory.create("ntm", target_accuracy=0.75).fit(train, seed=seed, heldout=heldout)
        assert 0.75 <= report.heldout_accuracy <= 0.85, seed


def test_read_costs_at_most_three_bare_reads(fitted, phobia):
    # The bare work: encode a batch of 8 and one product with the stored features, one softmax.
    memory, _ = fitted
    train, heldout = phobia
    encoder = memory.encoder
    obs = torch.from_numpy(heldout.obs[:8])
    stored = encoder.encode(encoder.batch(train.obs)[0])

    def bare():
        with torch.inference_mode():
            return torch.softmax(encoder.encode(obs) @ stored.T, dim=1)

    def ntm():
        with torch.inference_mode():
            return memory.score(encoder.encode(obs))

    times = {bare: [], ntm: []}
    for _ in range(15):
        for fn, samples in times.items():
            start = time.perf_counter()
            for _ in range(300):
                fn()
            samples.append(time.perf_counter() - start)
    ratio = statistics.median(times[ntm]) / statistics.median(times[bare])
    assert ratio <= 3, f"the ntm read costs {ratio:.2f} bare reads"
