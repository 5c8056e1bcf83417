"""The plugin is found through its entry point, the way a third party's would be."""

from __future__ import annotations

import fir_memory
from fir_memory_nam import NAMConfig, NAMMemory


def test_the_entry_point_is_listed_with_its_distribution() -> None:
    records = [info for info in fir_memory.list_backends() if info.name == "nam"]
    assert len(records) == 1
    assert records[0].distribution == "fir-memory-nam"
    assert records[0].value == "fir_memory_nam.memory:NAMMemory"


def test_create_builds_the_backend_with_its_config() -> None:
    memory = fir_memory.create("nam", key_dim=16, erase_probability=0.5)
    assert type(memory) is NAMMemory
    assert memory.config == NAMConfig(key_dim=16, erase_probability=0.5)
    assert memory.name == "nam"
    assert memory.key.weight.shape == (16, memory.encoder.feature_dim)
