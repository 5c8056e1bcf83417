"""Shared fixtures: the standard Empty-room phobia data and one default fit of it."""

from __future__ import annotations

import pytest
import torch

from fir_memory.phobia import PhobiaDataset, collect_with_heldout
from fir_memory_nam import NAMMemory

# The fits' matrices are small (128 x 539 x 64): on a shared CPU a second thread only
# waits for a core, and a default fit takes several times longer.
torch.set_num_threads(1)


@pytest.fixture(scope="session")
def phobia() -> tuple[PhobiaDataset, PhobiaDataset]:
    """64 shots per class to fit on and a held-out set of fresh rooms (256 per class), seed 0."""
    return collect_with_heldout(64, seed=0)


@pytest.fixture(scope="session")
def fitted(phobia: tuple[PhobiaDataset, PhobiaDataset]) -> NAMMemory:
    """The default NAM memory fitted on the phobia data with seed 0 (treat as read-only)."""
    train, heldout = phobia
    memory = NAMMemory()
    memory.report = memory.fit(train, seed=0, heldout=heldout)
    return memory
