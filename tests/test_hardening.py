"""Hostile and careless input (issue 14): checkpoints, configs, sizes, non-finite numbers, error types.

Each test names the numbered point of the issue it pins down.
"""

from __future__ import annotations

import json
import math
import os
import struct
import time
import zipfile

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import save_file

import fir_memory
from fir_memory import checkpoint
from fir_memory.cli import main as cli
from fir_memory.dataset import PhobiaDataset
from fir_memory.errors import (
    BackendImportError,
    CheckpointError,
    ConfigError,
    DataError,
    FirMemoryError,
)
from fir_memory.minigrid.collection import collect, labelled
from fir_memory.specs import parse_spec

from .test_registry import install_fake_plugin

# -- helpers ---------------------------------------------------------------------------------


def read(path):
    with safe_open(path, "pt") as archive:
        return dict(archive.metadata()), {key: archive.get_tensor(key) for key in archive.keys()}


def write(path, metadata, tensors, *, rehash=True):
    """Write a checkpoint; ``rehash`` forges its digest, as a deliberate edit would."""
    metadata = dict(metadata)
    if rehash and hasattr(checkpoint, "digest"):
        metadata["sha256"] = checkpoint.digest(metadata, tensors)
    save_file(tensors, path, metadata=metadata)


def edit_config(path, **changes):
    metadata, tensors = read(path)
    config = json.loads(metadata["config"])
    config.update(changes)
    metadata["config"] = json.dumps(config)
    write(path, metadata, tensors)


@pytest.fixture(scope="module")
def small():
    return collect(8, seed=3)


@pytest.fixture(scope="module")
def saved(tmp_path_factory, small):
    """Fitted memories of every backend (quick budgets), saved once: name -> bytes of the file."""
    folder = tmp_path_factory.mktemp("saved")
    specs = {
        "knn": {},
        "knn-dense": {"focus_sigma": 1.0},
        "hopfield": {"episodes": 2},
        "ntm": {"episodes": 2},
        "ntm-slots": {"episodes": 2, "slots": 4},
        "nam": {"episodes": 2, "calibration_episodes": 1},
    }
    files = {}
    for label, config in specs.items():
        memory = fir_memory.create(label.split("-")[0], **config)
        memory.fit(small, seed=0)
        path = folder / f"{label}.safetensors"
        memory.save(path)
        files[label] = path.read_bytes()
    return files


@pytest.fixture
def copy(tmp_path, saved):
    def make(label):
        path = tmp_path / f"{label}.safetensors"
        path.write_bytes(saved[label])
        return path

    return make


def refused(path, *patterns):
    with pytest.raises(CheckpointError) as caught:
        fir_memory.load(path)
    for pattern in patterns:
        assert pattern in str(caught.value), str(caught.value)
    return str(caught.value)


# -- 1. the contents of a checkpoint are checked against its backend -------------------------


def test_every_saved_backend_still_loads_and_gives_the_same_fear(copy, small):
    for label in ("knn", "knn-dense", "hopfield", "ntm", "ntm-slots", "nam"):
        loaded = fir_memory.load(copy(label))
        again = fir_memory.load(copy(label))
        assert np.array_equal(loaded.fear(small.obs), again.fear(small.obs))


def test_1_a_tensor_of_the_wrong_shape_is_refused_naming_it_and_the_expected_shape(copy):
    path = copy("knn")
    metadata, tensors = read(path)
    tensors["packed"] = torch.zeros(5, 3, dtype=torch.uint8)
    tensors["popcounts"] = torch.zeros(5, dtype=torch.int32)
    tensors["values"] = torch.zeros(5)
    write(path, metadata, tensors)
    refused(path, "'packed'", "(5, 3)", "(N, 68)")


def test_1_a_tensor_of_the_wrong_dtype_is_refused(copy):
    path = copy("hopfield")
    metadata, tensors = read(path)
    tensors["keys_t"] = tensors["keys_t"].double()
    write(path, metadata, tensors)
    refused(path, "'keys_t'", "float64", "float32")


@pytest.mark.parametrize("value", [2.0, -1.0, 0.5, math.nan, math.inf])
def test_1_labels_outside_0_and_1_are_refused(copy, value):
    path = copy("knn")
    metadata, tensors = read(path)
    tensors["values"] = tensors["values"].clone()
    tensors["values"][0] = value
    write(path, metadata, tensors)
    refused(path, "'values'")


@pytest.mark.parametrize(("label", "name"), [("hopfield", "avoid"), ("ntm", "label_memory")])
def test_1_label_buffers_of_other_backends_are_checked_too(copy, label, name):
    path = copy(label)
    metadata, tensors = read(path)
    tensors[name] = torch.full_like(tensors[name], 0.5)
    write(path, metadata, tensors)
    refused(path, f"'{name}'", "0 (other) and 1 (avoid)")


@pytest.mark.parametrize(
    ("label", "name"), [("knn-dense", "keys"), ("nam", "readout_weight"), ("ntm", "memory")]
)
def test_1_a_memory_filled_with_huge_or_non_finite_numbers_is_refused(copy, label, name):
    for fill in (1e30, math.inf, math.nan):
        path = copy(label)
        metadata, tensors = read(path)
        tensors[name] = torch.full_like(tensors[name], fill)
        write(path, metadata, tensors)
        refused(path, f"'{name}'")


def test_1_contents_of_different_lengths_are_refused(copy):
    path = copy("knn")
    metadata, tensors = read(path)
    tensors["values"] = tensors["values"][:3].clone()
    write(path, metadata, tensors)
    refused(path, "disagree in length")
    path = copy("knn")
    metadata, tensors = read(path)
    tensors["values"] = torch.zeros(0)  # no labels at all: it would fear nothing
    write(path, metadata, tensors)
    refused(path, "'values'")


def test_1_a_tensor_the_config_does_not_build_is_refused(copy):
    path = copy("nam")
    metadata, tensors = read(path)
    tensors["extra"] = torch.zeros(2)
    write(path, metadata, tensors)
    refused(path, "'extra'")


# -- 2. an edited config cannot give a silently wrong memory ----------------------------------


@pytest.mark.parametrize(("label", "field", "value"), [("knn", "metric", "cosine"), ("ntm", "head", "free")])
def test_2_a_config_edited_by_hand_is_refused(copy, label, field, value):
    path = copy(label)
    metadata, tensors = read(path)
    config = json.loads(metadata["config"])
    config[field] = value
    metadata["config"] = json.dumps(config)
    write(path, metadata, tensors, rehash=False)
    refused(path, "digest")


def test_2_a_damaged_tensor_is_refused(copy):
    path = copy("ntm")
    data = bytearray(path.read_bytes())
    data[-3] ^= 0x40  # a bit of the last tensor's last value
    path.write_bytes(bytes(data))
    refused(path, "digest")


# -- 3. resource bounds before allocation -----------------------------------------------------


def test_3_config_sizes_are_capped_on_creation():
    start = time.perf_counter()
    for name, field, value in [
        ("ntm", "hidden", 10**6),
        ("ntm", "hidden", 10**9),
        ("ntm", "slots", 10**9),
        ("hopfield", "projection_dim", 10**6),
        ("nam", "key_dim", 10**6),
        ("hopfield", "update_steps", 10**9),
        ("hopfield", "episodes", 10**9),
        ("ntm", "episodes", 10**9),
        ("nam", "calibration_episodes", 10**9),
        ("knn", "k", 10**9),
    ]:
        with pytest.raises(ConfigError, match=f"{field} must be at most") as caught:
            fir_memory.create(name, **{field: value})
        assert caught.value.field == field
    assert time.perf_counter() - start < 5


def test_3_a_small_checkpoint_asking_for_a_huge_model_is_refused_at_once(copy):
    path = copy("ntm")
    edit_config(path, hidden=10**6)
    start = time.perf_counter()
    refused(path, "hidden")
    assert time.perf_counter() - start < 5


def test_3_config_sizes_are_checked_against_the_file_before_anything_is_built(copy, monkeypatch):
    built = []
    from fir_memory_ntm.memory import NTMMemory

    original = NTMMemory.build

    def spy(self, feature_dim):
        original(self, feature_dim)
        if self.controller.weight.device.type != "meta":
            built.append(self.config.hidden)

    monkeypatch.setattr(NTMMemory, "build", spy)
    path = copy("ntm")
    edit_config(path, hidden=4000)  # within the cap, but not what the file holds
    refused(path, "'controller.", "4000")
    assert built == []


def test_3_a_vector_memory_whose_width_is_not_its_tensors_is_refused_before_building(tmp_path, monkeypatch):
    rng = np.random.default_rng(0)
    data = PhobiaDataset(rng.normal(size=(40, 6)).astype(np.float32), np.arange(40) % 2)
    memory = fir_memory.create("hopfield", encoder="vector", episodes=2)
    memory.fit(data, seed=0)
    path = tmp_path / "vector.safetensors"
    memory.save(path)
    metadata, tensors = read(path)
    encoder = json.loads(metadata["encoder"])
    encoder.update(feature_dim=10**6, mean=None, std=None)
    metadata["encoder"] = json.dumps(encoder)
    write(path, metadata, tensors)
    from fir_memory_hopfield.memory import HopfieldMemory

    built = []
    original = HopfieldMemory.build

    def spy(self, width):
        original(self, width)
        if self.query_projection.weight.device.type != "meta":
            built.append(width)

    monkeypatch.setattr(HopfieldMemory, "build", spy)
    refused(path, "'query_projection.weight'")
    assert 10**6 not in built  # 64 x 10**6 floats were never allocated


def _bomb(path, rows):
    """An .npz of ``rows`` all-zero views written in chunks: tiny on disk, large inflated."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        with archive.open("obs.npy", "w", force_zip64=True) as member:
            np.lib.format.write_array_header_1_0(
                member, {"descr": "|u1", "fortran_order": False, "shape": (rows, 7, 7, 3)}
            )
            chunk = bytes(147 * 10_000)
            for start in range(0, rows, 10_000):
                member.write(chunk[: 147 * min(10_000, rows - start)])
        with archive.open("labels.npy", "w") as member:
            np.lib.format.write_array(member, np.zeros(rows, dtype=np.int8))
        with archive.open("meta.npy", "w") as member:
            np.lib.format.write_array(member, np.array("{}"))


def test_3_a_dataset_that_would_inflate_beyond_the_bound_is_refused_before_decompression(tmp_path):
    path = tmp_path / "bomb.npz"
    _bomb(path, 2_000_000)  # about 0.3 MB on disk, 294 MB inflated
    assert path.stat().st_size < 2_000_000
    start = time.perf_counter()
    with pytest.raises(DataError, match="inflate"):
        PhobiaDataset.load(path)
    assert time.perf_counter() - start < 2
    small = tmp_path / "small.npz"
    _bomb(small, 1000)
    assert len(PhobiaDataset.load(small)) == 1000
    with pytest.raises(DataError, match="inflate"):
        PhobiaDataset.load(small, max_bytes=100_000)


def test_3_a_dataset_whose_header_declares_more_than_it_holds_is_refused(tmp_path):
    path = tmp_path / "liar.npz"
    with zipfile.ZipFile(path, "w") as archive:
        with archive.open("obs.npy", "w") as member:
            np.lib.format.write_array_header_1_0(
                member, {"descr": "|u1", "fortran_order": False, "shape": (10**9, 7, 7, 3)}
            )
            member.write(bytes(147))
        for name, array in (("labels.npy", np.zeros(1, dtype=np.int8)), ("meta.npy", np.array("{}"))):
            with archive.open(name, "w") as member:
                np.lib.format.write_array(member, array)
    with pytest.raises(DataError, match="declares"):
        PhobiaDataset.load(path)


# -- 4. non-finite numbers are not numbers -----------------------------------------------------


@pytest.mark.parametrize(
    ("name", "field"),
    [("knn", "delta"), ("knn", "bandwidth"), ("hopfield", "learning_rate"), ("hopfield", "beta"),
     ("ntm", "max_strength"), ("nam", "scale"), ("knn", "focus_sigma")],
)  # fmt: skip
@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan, 1e39])
def test_4_inf_and_nan_are_refused_for_every_float_field(name, field, value):
    with pytest.raises(ConfigError, match="finite") as caught:
        fir_memory.create(name, **{field: value})
    assert caught.value.field == field


def test_4_a_spec_with_inf_is_refused():
    spec = parse_spec("knn[delta=inf]")
    with pytest.raises(ConfigError, match="delta"):
        fir_memory.create(spec.name, **spec.config)


def test_4_a_checkpoint_with_json_infinity_is_refused(copy):
    path = copy("knn")
    metadata, tensors = read(path)
    metadata["config"] = metadata["config"].replace('"delta": 0.001', '"delta": Infinity')
    assert "Infinity" in metadata["config"]
    write(path, metadata, tensors)
    refused(path, "config")


# -- 5. every failure is a FirMemoryError --------------------------------------------------------


def test_5_a_deeply_nested_header_is_refused(tmp_path):
    header = b"[" * 200_000 + b"]" * 200_000
    path = tmp_path / "deep.safetensors"
    path.write_bytes(struct.pack("<Q", len(header)) + header)
    refused(path, "not a fir-memory checkpoint")
    metadata = {"format": "fir-memory-checkpoint", "format_version": "2", "backend": "knn",
                "config": "[" * 100_000 + "]" * 100_000, "encoder": "{}", "fitted": "true"}  # fmt: skip
    path = tmp_path / "deep-config.safetensors"
    write(path, metadata, {})
    refused(path, "config")


@pytest.mark.parametrize(
    ("field", "text"), [("config", "[1, 2]"), ("config", '"knn"'), ("encoder", "[]"), ("fitted", '"yes"')]
)
def test_5_header_fields_of_the_wrong_type_are_refused(copy, field, text):
    path = copy("knn")
    metadata, tensors = read(path)
    metadata[field] = text
    write(path, metadata, tensors)
    refused(path, field)


def test_5_a_config_field_called_name_is_a_config_error():
    with pytest.raises(ConfigError, match="no field 'name'"):
        fir_memory.create("knn", name="x")
    spec = parse_spec("knn[name=x]")
    with pytest.raises(ConfigError):
        fir_memory.create(spec.name, **spec.config)
    with pytest.raises(FirMemoryError):
        fir_memory.create(42)


def _npz(path, **arrays):
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)


def test_5_damaged_datasets_are_data_errors(tmp_path):
    views = np.zeros((2, 7, 7, 3), dtype=np.uint8)
    _npz(tmp_path / "list-meta.npz", obs=views, labels=np.array([0, 1]), meta=np.array("[1, 2]"))
    with pytest.raises(DataError, match="meta"):
        PhobiaDataset.load(tmp_path / "list-meta.npz")
    _npz(tmp_path / "text-labels.npz", obs=views, labels=np.array(["a", "b"]), meta=np.array("{}"))
    with pytest.raises(DataError, match="labels"):
        PhobiaDataset.load(tmp_path / "text-labels.npz")
    with pytest.raises(DataError, match="folder"):
        PhobiaDataset.load(tmp_path)
    with pytest.raises(DataError, match="no phobia dataset"):
        PhobiaDataset.load(tmp_path / "missing.npz")


def test_5_ragged_lists_seeds_and_counts_of_the_wrong_type_are_data_errors():
    with pytest.raises(DataError, match="rectangular"):
        PhobiaDataset([[1, 2], [3]], [0, 1])
    with pytest.raises(DataError, match="meta"):
        PhobiaDataset(np.zeros((2, 3)), [0, 1], meta=[1, 2])
    data = PhobiaDataset(np.zeros((4, 3)), [0, 1, 0, 1])
    with pytest.raises(DataError, match="seed"):
        data.split(seed="abc")
    with pytest.raises(DataError, match="heldout"):
        data.split("half")
    for kwargs in ({"seed": "abc"}, {"seed": -1}, {"seed": 1.5}):
        with pytest.raises(DataError, match="seed"):
            collect(4, **kwargs)
    with pytest.raises(DataError, match="shots_per_class"):
        collect("4")
    with pytest.raises(DataError, match="sizes"):
        collect(4, sizes=("a",))
    with pytest.raises(DataError, match="n must"):
        labelled("MiniGrid-LavaGapS7-v0", 3.5)


def test_5_saving_to_a_folder_or_a_missing_folder_is_a_checkpoint_error(tmp_path):
    memory = fir_memory.create("knn")
    memory.clear()  # fitted, so that only the path is wrong
    with pytest.raises(CheckpointError, match="is a folder"):
        memory.save(tmp_path)
    with pytest.raises(CheckpointError, match="does not exist"):
        memory.save(tmp_path / "no" / "such" / "m.safetensors")
    with pytest.raises(CheckpointError, match="folder"):
        fir_memory.load(tmp_path)


def _one_error_line(capsys, command):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"fir-memory {command}: error: "), err
    return err[0]


def test_5_the_cli_turns_each_failure_into_one_error_line(tmp_path, small, capsys):
    data = tmp_path / "data.npz"
    small.save(data)
    assert cli(["fit", "knn", str(data), "-o", str(tmp_path)]) == 2
    assert "is a folder" in _one_error_line(capsys, "fit")
    assert cli(["fit", "knn[name=x]", str(data), "-o", str(tmp_path / "m.safetensors")]) == 2
    assert "no field 'name'" in _one_error_line(capsys, "fit")
    assert cli(["fit", "knn[delta=inf]", str(data), "-o", str(tmp_path / "m.safetensors")]) == 2
    assert "finite" in _one_error_line(capsys, "fit")
    bad = tmp_path / "bad.npz"
    _npz(bad, obs=small.obs, labels=small.labels, meta=np.array("[1]"))
    assert cli(["fit", "knn", str(bad), "-o", str(tmp_path / "m.safetensors")]) == 2
    assert "meta" in _one_error_line(capsys, "fit")
    assert cli(["fit", "knn", str(tmp_path / "missing.npz"), "-o", str(tmp_path / "m.safetensors")]) == 2
    _one_error_line(capsys, "fit")
    assert cli(["collect", str(tmp_path / "c.npz"), "--sizes", "5,x"]) == 2
    assert "--sizes" in _one_error_line(capsys, "collect")
    assert cli(["score", str(tmp_path), "MiniGrid-LavaGapS7-v0"]) == 2
    _one_error_line(capsys, "score")
    assert not (tmp_path / "m.safetensors").exists()


def test_5_a_plugin_that_calls_sys_exit_at_import_does_not_end_backends_check(tmp_path, monkeypatch, capsys):
    monkeypatch.syspath_prepend(str(tmp_path))
    install_fake_plugin(tmp_path, "fir-memory-quitter", "quitter", source="import sys\nsys.exit(3)\n")
    with pytest.raises(BackendImportError, match="fir-memory-quitter.*SystemExit"):
        fir_memory.create("quitter")
    assert cli(["backends", "--check"]) == 1
    out = capsys.readouterr().out
    assert "quitter" in out and "SystemExit" in out
    assert "knn" in out and "ok" in out


def test_errors_are_firmemoryerrors_and_the_builtins_callers_expect(tmp_path):
    with pytest.raises(FileNotFoundError):
        PhobiaDataset.load(tmp_path / "missing.npz")
    with pytest.raises(ValueError):
        fir_memory.create("knn", delta=math.inf)
    assert os.path.exists(tmp_path)
