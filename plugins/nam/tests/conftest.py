"""Shared fixtures: the standard Empty-room phobia data (shared by every suite) and one default fit of it."""

from __future__ import annotations

import pytest
import torch

from fir_memory.dataset import PhobiaDataset
from fir_memory.testing import fixtures
from fir_memory_nam import NAMMemory

phobia = fixtures.phobia  # 64 shots per class to fit on and 256 per class of fresh rooms, seed 0
cartpole_danger = fixtures.cartpole_danger  # the CartPole danger task, seeds 0-2

# The fits' matrices are small (128 x 539 x 64): on a shared CPU a second thread only
# waits for a core, and a default fit takes several times longer.
torch.set_num_threads(1)


@pytest.fixture(scope="session")
def fitted(phobia: tuple[PhobiaDataset, PhobiaDataset]) -> NAMMemory:
    """The default NAM memory fitted on the phobia data with seed 0 (treat as read-only)."""
    train, heldout = phobia
    memory = NAMMemory()
    memory.report = memory.fit(train, seed=0, heldout=heldout)
    return memory
