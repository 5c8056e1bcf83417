"""Shared fixtures: the standard phobia data (shared by every suite) and one default fit of it."""

from __future__ import annotations

import pytest
import torch

import fir_memory
from fir_memory.testing import fixtures

phobia = fixtures.phobia  # Empty-room phobia data, 64 shots per class, 256 per class held out (seed 0)
cartpole_danger = fixtures.cartpole_danger  # the CartPole danger task, seeds 0-2

# The fits' matrices are small: on a shared CPU a second thread only waits for a core.
torch.set_num_threads(1)


@pytest.fixture(scope="session")
def fitted(phobia):
    """(memory, report): the default ntm config fitted on ``phobia`` under seed 0."""
    train, heldout = phobia
    memory = fir_memory.create("ntm")
    report = memory.fit(train, seed=0, heldout=heldout)
    return memory, report
