"""Pytest fixtures shared by the test suites of fir-memory and of its backends.

Use them from a ``conftest.py`` (this module needs pytest, which fir-memory does not)::

    from fir_memory.testing import fixtures

    phobia = fixtures.phobia
"""

from __future__ import annotations

import pytest

from fir_memory.phobia import PhobiaDataset
from fir_memory.testing.data import standard_phobia


@pytest.fixture(scope="session")
def phobia() -> tuple[PhobiaDataset, PhobiaDataset]:
    """The standard pair: 64 shots per class to fit on, 256 per class of fresh rooms held out (seed 0)."""
    return standard_phobia()
