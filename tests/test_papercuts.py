"""Small promises: create takes a spec string; an unfitted memory is not saved."""

import pytest

import fir_memory
from fir_memory import CheckpointError


def test_create_takes_a_spec_string_and_keywords_win():
    memory = fir_memory.create("knn[focus_sigma=1.0,k=3]")
    assert memory.config.focus_sigma == 1.0 and memory.config.k == 3 and memory.name == "knn"
    assert fir_memory.create("knn[k=3]", k=7).config.k == 7


def test_an_unfitted_memory_is_not_saved_and_the_error_names_the_path(tmp_path):
    target = tmp_path / "memory.safetensors"
    with pytest.raises(CheckpointError, match="not fitted") as caught:
        fir_memory.create("knn").save(target)
    assert str(target) in str(caught.value) and not target.exists()
