"""The memory matrix is part of the saved state: a reloaded memory gives identical fear."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from safetensors import safe_open

import fir_memory
from fir_memory.phobia import PhobiaDataset
from fir_memory_nam import NAMMemory


def test_a_reloaded_memory_gives_identical_fear(
    fitted: NAMMemory, phobia: tuple[PhobiaDataset, PhobiaDataset], tmp_path: Path
) -> None:
    train, heldout = phobia
    path = tmp_path / "nam.safetensors"
    fitted.save(path)
    with safe_open(str(path), framework="pt") as archive:
        assert {"memory", "class_mass", "key.weight", "log_scale"} <= set(archive.keys())
    loaded = fir_memory.load(path)
    assert isinstance(loaded, NAMMemory) and loaded.fitted
    assert loaded.config == fitted.config
    assert torch.equal(loaded.memory, fitted.memory)
    assert torch.equal(loaded.class_mass, fitted.class_mass)
    obs = np.concatenate([heldout.obs, train.obs])
    assert np.array_equal(loaded.fear_of(obs), fitted.fear_of(obs))
    # The fear comes from the saved memory matrix: reading it unfolded gives the same values.
    features = loaded.encoder.encode(loaded.encoder.batch(heldout.obs)[0])
    with torch.no_grad():
        unfolded = loaded.read_fear(loaded.memory, loaded.class_mass, loaded.keys(features)).numpy()
    np.testing.assert_allclose(unfolded, loaded.fear_of(heldout.obs), atol=1e-5)


def test_a_vector_memory_round_trips_too(tmp_path: Path) -> None:
    generator = torch.Generator().manual_seed(0)
    labels = torch.arange(40) % 2
    obs = torch.randn(40, 6, generator=generator) + 2.0 * labels.unsqueeze(1)
    memory = fir_memory.create("nam", encoder="vector", key_dim=4, episodes=20, calibration_episodes=5)
    memory.fit(PhobiaDataset(obs.numpy(), labels.numpy()), seed=1)
    memory.save(tmp_path / "vector.safetensors")
    loaded = fir_memory.load(tmp_path / "vector.safetensors")
    assert np.array_equal(loaded.fear(obs.numpy()), memory.fear(obs.numpy()))
