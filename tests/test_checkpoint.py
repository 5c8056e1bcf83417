"""Checkpoints: round trips, and refusal of missing, damaged, foreign and hostile files."""

import json
import os
import pickle
import struct

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

import fir_memory
from fir_memory import CheckpointError, MissingCheckpointError
from fir_memory.checkpoint import describe, digest


@pytest.fixture(scope="module")
def fitted_knn(phobia_pair):
    memory = fir_memory.create("knn", k=3, focus_sigma=1.5)
    memory.fit(phobia_pair[0], seed=2)
    return memory


def test_a_reloaded_memory_gives_identical_fear(tmp_path, fitted_knn, phobia_pair):
    path = tmp_path / "knn.safetensors"
    fitted_knn.save(path)
    loaded = fir_memory.load(path)
    assert type(loaded) is type(fitted_knn) and loaded.name == "knn"
    assert loaded.config == fitted_knn.config
    assert loaded.keys.shape == fitted_knn.keys.shape
    assert np.array_equal(loaded.fear(phobia_pair[1].obs), fitted_knn.fear(phobia_pair[1].obs))
    assert type(fitted_knn).load(path).config.k == 3
    assert describe(path)["config"]["focus_sigma"] == 1.5


def test_a_missing_checkpoint_is_named(tmp_path):
    with pytest.raises(MissingCheckpointError, match="no checkpoint file at"):
        fir_memory.load(tmp_path / "nothing.safetensors")
    with pytest.raises(FileNotFoundError):
        fir_memory.load(tmp_path / "nothing.safetensors")


def test_a_truncated_checkpoint_is_refused(tmp_path, fitted_knn):
    path = tmp_path / "knn.safetensors"
    fitted_knn.save(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError):
        fir_memory.load(path)
    path.write_bytes(data[:5])
    with pytest.raises(CheckpointError, match="only 5 bytes"):
        fir_memory.load(path)


def test_random_bytes_and_foreign_safetensors_are_refused(tmp_path):
    noise = tmp_path / "noise.safetensors"
    noise.write_bytes(os.urandom(4096))
    with pytest.raises(CheckpointError, match="not a fir-memory checkpoint"):
        fir_memory.load(noise)
    foreign = tmp_path / "foreign.safetensors"
    save_file({"weight": torch.zeros(2)}, foreign, metadata={"format": "pt"})
    with pytest.raises(CheckpointError, match="safetensors file but not a fir-memory checkpoint"):
        fir_memory.load(foreign)


class _Exploit:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_a_pickle_that_would_run_code_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "pwned"
    hostile = tmp_path / "hostile.safetensors"
    hostile.write_bytes(pickle.dumps(_Exploit(str(marker))))
    with pytest.raises(CheckpointError, match="pickle"):
        fir_memory.load(hostile)
    assert not marker.exists()
    archive = tmp_path / "hostile.pt"
    torch.save({"state": _Exploit(str(marker))}, archive)
    with pytest.raises(CheckpointError, match="torch.save"):
        fir_memory.load(archive)
    assert not marker.exists()


def test_a_checkpoint_of_another_format_version_is_refused(tmp_path, fitted_knn):
    path = tmp_path / "knn.safetensors"
    fitted_knn.save(path)
    raw = path.read_bytes()
    (length,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + length])
    header["__metadata__"]["format_version"] = "7"
    encoded = json.dumps(header, separators=(",", ":")).encode().ljust(length)
    assert len(encoded) == length
    path.write_bytes(raw[:8] + encoded + raw[8 + length :])
    with pytest.raises(CheckpointError, match="format version 7"):
        fir_memory.load(path)


def test_tensors_that_do_not_match_the_backend_are_refused(tmp_path, fitted_knn):
    path = tmp_path / "knn.safetensors"
    fitted_knn.save(path)
    from safetensors import safe_open

    with safe_open(path, "pt") as archive:
        metadata = archive.metadata()
        tensors = {key: archive.get_tensor(key) for key in archive.keys()}
    tensors["unexpected"] = torch.zeros(1)
    save_file(tensors, path, metadata=metadata)
    # Judged from the header, before any tensor is read or hashed: digest forged or not.
    with pytest.raises(CheckpointError, match="does not match backend 'knn'.*'unexpected'"):
        fir_memory.load(path)
    metadata["sha256"] = digest(metadata, tensors)  # as a deliberate forgery would
    save_file(tensors, path, metadata=metadata)
    with pytest.raises(CheckpointError, match="does not match backend 'knn'.*'unexpected'"):
        fir_memory.load(path)


def test_a_checkpoint_of_an_uninstalled_backend_names_it(tmp_path, constant_memory):
    path = tmp_path / "constant.safetensors"
    constant_memory(0.3).save(path)
    assert fir_memory.load(path).fear(np.ones((7, 7, 3), dtype=np.uint8)) == pytest.approx(0.3)
    fir_memory.registry.unregister_backend("test-constant")
    with pytest.raises(fir_memory.UnknownBackendError, match="'test-constant'"):
        fir_memory.load(path)


def test_saving_an_unregistered_class_is_refused(tmp_path):
    class Unregistered(fir_memory.FearMemory):
        requires_fit = False

        def score(self, features):
            return features[:, 0]

    with pytest.raises(CheckpointError, match="not registered"):
        Unregistered().save(tmp_path / "x.safetensors")
    assert not (tmp_path / "x.safetensors").exists()


def test_loading_leaves_the_global_rng_alone(tmp_path, phobia_pair):
    path = tmp_path / "hopfield.safetensors"
    learned = fir_memory.create("hopfield", episodes=1)  # its build() initialises a projection
    learned.fit(phobia_pair[0], heldout=phobia_pair[1])
    learned.save(path)
    torch.manual_seed(11)
    expected = torch.rand(1)
    torch.manual_seed(11)
    fir_memory.load(path)
    assert torch.equal(torch.rand(1), expected)
