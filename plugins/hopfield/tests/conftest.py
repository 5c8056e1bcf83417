"""Shared fixtures: the reference vectors, the standard phobia data and fitted memories."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from fir_memory import create
from fir_memory.testing import fixtures

phobia = fixtures.phobia  # the standard phobia data, shared by every suite
cartpole_danger = fixtures.cartpole_danger  # the CartPole danger task, seeds 0-2

# The fits' matrices are small: on a shared CPU a second thread only waits for a core.
torch.set_num_threads(1)

REFERENCE = Path(__file__).parent / "data" / "hopfield_reference.npz"


@pytest.fixture(scope="session")
def reference() -> tuple[list[dict], dict[str, np.ndarray]]:
    """The manifest and arrays of ``hopfield_reference.npz``."""
    with np.load(REFERENCE, allow_pickle=False) as archive:
        arrays = {key: archive[key] for key in archive.files}
    return json.loads(str(arrays.pop("manifest"))), arrays


@pytest.fixture(scope="session")
def trained(phobia):
    """A default (trained-mode) memory fitted on the phobia data, with its report."""
    train, heldout = phobia
    memory = create("hopfield")
    return memory, memory.fit(train, seed=0, heldout=heldout)


@pytest.fixture(scope="session")
def static_focus(phobia):
    """A static-mode memory with the egocentric focus, fitted on the phobia data, with its report."""
    train, heldout = phobia
    memory = create("hopfield", mode="static", focus_sigma=1.0)
    return memory, memory.fit(train, seed=0, heldout=heldout)
