"""Pytest fixtures shared by the test suites of fir-memory and of its backends.

Use them from a ``conftest.py`` (this module needs pytest, which fir-memory does not)::

    from fir_memory.testing import fixtures

    phobia = fixtures.phobia
    cartpole_danger = fixtures.cartpole_danger
"""

from __future__ import annotations

import pytest

from fir_memory.cartpole import danger_pair
from fir_memory.dataset import PhobiaDataset
from fir_memory.testing.data import standard_phobia

CARTPOLE_SEEDS = (0, 1, 2)
"""The seeds of :func:`cartpole_danger`: each gives its own data and is the fit's seed too."""


@pytest.fixture(scope="session")
def phobia() -> tuple[PhobiaDataset, PhobiaDataset]:
    """The standard pair: 64 shots per class to fit on, 256 per class of fresh rooms held out (seed 0)."""
    return standard_phobia()


@pytest.fixture(scope="session")
def cartpole_danger() -> dict[int, tuple[PhobiaDataset, PhobiaDataset]]:
    """The CartPole danger task of :mod:`fir_memory.cartpole` for each of :data:`CARTPOLE_SEEDS`.

    Returns:
        Per seed, :func:`~fir_memory.cartpole.danger_pair` of that seed: 64 states per class to
        fit on and 256 per class of other episodes held out, float32 vectors (N, 4) for
        ``encoder="vector"``.
    """
    return {seed: danger_pair(64, 256, seed=seed) for seed in CARTPOLE_SEEDS}
