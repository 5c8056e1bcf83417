"""The memory matrix is part of the saved state, and a reloaded memory reads it.

That a reloaded memory gives identical fear is part of the backend contract
(``test_contract.py``); what is NAM's own is checked here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from safetensors import safe_open

import fir_memory
from fir_memory.dataset import PhobiaDataset
from fir_memory_nam import NAMMemory


def test_a_reloaded_memory_holds_and_reads_its_memory_matrix(
    fitted: NAMMemory, phobia: tuple[PhobiaDataset, PhobiaDataset], tmp_path: Path
) -> None:
    _, heldout = phobia
    path = tmp_path / "nam.safetensors"
    fitted.save(path)
    with safe_open(str(path), framework="pt") as archive:
        assert {"memory", "class_mass", "key.weight", "log_scale"} <= set(archive.keys())
    loaded = fir_memory.load(path)
    assert isinstance(loaded, NAMMemory) and loaded.fitted
    assert loaded.config == fitted.config
    assert torch.equal(loaded.memory, fitted.memory)
    assert torch.equal(loaded.class_mass, fitted.class_mass)
    # The fear comes from the saved memory matrix: reading it unfolded gives the same values.
    features = loaded.encoder.encode(loaded.encoder.batch(heldout.obs)[0])
    with torch.no_grad():
        unfolded = loaded.read_fear(loaded.memory, loaded.class_mass, loaded.keys(features)).numpy()
    np.testing.assert_allclose(unfolded, loaded.fear_of(heldout.obs), atol=1e-5)
