"""Shared fixtures: the standard phobia data and one memory fitted on it with the default config."""

from __future__ import annotations

import pytest

import fir_memory
from fir_memory.phobia import PhobiaDataset, collect_with_heldout


@pytest.fixture(scope="session")
def phobia() -> tuple[PhobiaDataset, PhobiaDataset]:
    """Empty-room phobia data, 64 shots per class, and its held-out set of fresh rooms (seed 0)."""
    return collect_with_heldout(64, seed=0)


@pytest.fixture(scope="session")
def fitted(phobia):
    """(memory, report): the default ntm config fitted on ``phobia`` under seed 0."""
    train, heldout = phobia
    memory = fir_memory.create("ntm")
    report = memory.fit(train, seed=0, heldout=heldout)
    return memory, report
