"""Checkpoints that cannot lie (issue 28, item 1).

The digest is public: an editor recomputes it. So every case here edits a saved
checkpoint as an attacker would (header or tensor changed, ``sha256`` recomputed
with :func:`fir_memory.checkpoint.digest`) and checks that the file is refused,
or, for the keyed signature, that only a holder of the key can make a file that
loads with it.
"""

from __future__ import annotations

import json
import struct
import time

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

import fir_memory
from fir_memory import checkpoint
from fir_memory.checkpoint import OldFormatError, SignatureError
from fir_memory.errors import ArgumentTypeError, CheckpointError, InvalidArgumentError
from fir_memory.minigrid.collection import collect
from fir_memory.testing.checkpoints import forge, read

KEY = b"a secret key of 32 bytes, really"


@pytest.fixture(scope="module")
def views():
    return collect(8, seed=3)


@pytest.fixture(scope="module")
def vectors():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(40, 5)).astype(np.float32)
    return obs, (obs[:, 0] > 0).astype(np.int64)


@pytest.fixture
def knn_file(tmp_path, views):
    memory = fir_memory.create("knn", k=3)
    memory.fit(views, seed=0)
    path = tmp_path / "knn.safetensors"
    memory.save(path)
    return path


@pytest.fixture
def vector_knn_file(tmp_path, vectors):
    memory = fir_memory.create("knn", encoder="vector", k=3)
    memory.fit(fir_memory.PhobiaDataset(vectors[0], vectors[1]), seed=0)
    path = tmp_path / "knn-vector.safetensors"
    memory.save(path)
    return path


# -- old formats only when asked for --------------------------------------------------------------


def test_format_1_loads_only_when_asked_for(knn_file, views):
    expected = fir_memory.load(knn_file).fear(views.obs)
    _, tensors = read(knn_file)
    values = tensors["values"].clone()
    values[:] = 1.0  # an edit the digest would catch: every stored view an avoid
    forge(
        knn_file, metadata={"format_version": "1", "sha256": None}, tensors={"values": values}, rehash=False
    )
    with pytest.raises(OldFormatError, match="format 1.*allow_old_format=True"):
        fir_memory.load(knn_file)
    with pytest.raises(OldFormatError):
        fir_memory.FearMemory.load(knn_file)
    with pytest.warns(UserWarning, match="format 1"):
        again = fir_memory.load(knn_file, allow_old_format=True)
    assert np.all(again.fear(views.obs) == 1.0)  # loaded as asked: what its contents say
    assert not np.all(expected == 1.0)


def test_format_2_without_its_digest_is_refused(knn_file):
    forge(knn_file, metadata={"sha256": None}, rehash=False)
    with pytest.raises(CheckpointError, match="lacks its digest 'sha256'"):
        fir_memory.load(knn_file)


# -- the header judged before any tensor is read ------------------------------------------------


def test_a_header_of_a_million_tensors_is_refused_at_once(tmp_path):
    entries = {f"t{i}": {"dtype": "F32", "shape": [0], "data_offsets": [0, 0]} for i in range(1_000_000)}
    entries["__metadata__"] = {"format": "fir-memory-checkpoint", "format_version": "2", "backend": "knn"}
    header = json.dumps(entries).encode()
    path = tmp_path / "many.safetensors"
    path.write_bytes(struct.pack("<Q", len(header)) + header)
    start = time.perf_counter()
    with pytest.raises(CheckpointError, match="more than 1024 tensors"):
        fir_memory.load(path)
    assert time.perf_counter() - start < 2.0


def test_a_header_that_lists_too_many_tensors_is_refused(tmp_path, knn_file):
    _, tensors = read(knn_file)
    metadata = read(knn_file)[0]
    tensors.update({f"extra{i}": torch.zeros(0) for i in range(1100)})
    metadata["sha256"] = checkpoint.digest(metadata, tensors)
    save_file(tensors, knn_file, metadata=metadata)
    with pytest.raises(CheckpointError, match="more than 1024 tensors|lists 1105 tensors"):
        fir_memory.load(knn_file)


def test_tensors_unknown_to_the_config_are_refused_unread(knn_file, monkeypatch):
    forge(knn_file, tensors={"extra": torch.zeros(3)})

    def must_not_read(where):
        raise AssertionError("tensors were read before the header was judged")

    monkeypatch.setattr(checkpoint, "_read_tensors", must_not_read)
    with pytest.raises(CheckpointError, match="'extra', which that config does not build"):
        fir_memory.load(knn_file)
    _, tensors = read(knn_file)
    del tensors["extra"]
    tensors["packed"] = torch.zeros(4, 3, dtype=torch.uint8)  # the wrong width of a row
    metadata = read(knn_file)[0]
    metadata["sha256"] = checkpoint.digest(metadata, tensors)
    save_file(tensors, knn_file, metadata=metadata)
    with pytest.raises(CheckpointError, match="'packed' has shape \\(4, 3\\).*expects \\(N, 68\\)"):
        fir_memory.load(knn_file)


# -- content checks: a recomputed digest cannot make a memory inconsistent with its config -------


def test_knn_metric_edited_to_cosine_is_refused(knn_file):
    forge(knn_file, config={"metric": "cosine"})
    with pytest.raises(CheckpointError, match="'packed' holds \\d+ rows; expected none.*'cosine'"):
        fir_memory.load(knn_file)


@pytest.mark.parametrize("change", [-5, 1, 1000])
def test_knn_popcounts_must_count_the_packed_bits(knn_file, change):
    _, tensors = read(knn_file)
    popcounts = tensors["popcounts"].clone()
    popcounts[2] += change
    forge(knn_file, tensors={"popcounts": popcounts})
    with pytest.raises(
        CheckpointError, match="'popcounts' holds .* for row 2; expected the row's number of ones"
    ):
        fir_memory.load(knn_file)


def test_knn_packed_rows_must_be_views_of_the_encoder(knn_file):
    _, tensors = read(knn_file)
    packed, popcounts = tensors["packed"].clone(), tensors["popcounts"].clone()
    packed[1, -1] |= 0x01  # a bit beyond the 539 features (bits are packed first feature highest)
    forge(knn_file, tensors={"packed": packed})
    with pytest.raises(CheckpointError, match="bits set beyond the 539 features in row 1"):
        fir_memory.load(knn_file)
    packed = read(knn_file)[1]["packed"].clone()
    packed[1, -1] &= 0xE0  # the padding cleared again
    packed[1, 0] ^= 0x01  # one one more or less, its count kept consistent
    popcounts[1] = int(torch.from_numpy(np.unpackbits(packed[1].numpy())).sum())
    forge(knn_file, tensors={"packed": packed, "popcounts": popcounts})
    with pytest.raises(CheckpointError, match="stored row 1 of 'packed' has \\d+ ones; expected 49"):
        fir_memory.load(knn_file)


def test_knn_rows_of_both_storages_are_refused(knn_file):
    _, tensors = read(knn_file)
    rows = len(tensors["values"])
    forge(knn_file, tensors={"keys": torch.zeros(rows, 539)})
    with pytest.raises(CheckpointError, match="'keys' holds \\d+ rows; expected none"):
        fir_memory.load(knn_file)


def test_knn_feature_weights_are_relieff_weights(vector_knn_file):
    _, tensors = read(vector_knn_file)
    scale = tensors["feature_scale"]
    assert scale.shape == (5,) and float(scale.max()) == 1.0
    forge(vector_knn_file, tensors={"feature_scale": scale * 7})
    with pytest.raises(CheckpointError, match="'feature_scale'.*in \\[0, 1\\], the largest 1"):
        fir_memory.load(vector_knn_file)


def test_a_vector_encoders_standard_deviation_of_0_is_refused(vector_knn_file):
    std = json.loads(read(vector_knn_file)[0]["encoder"])["std"]
    forge(vector_knn_file, encoder={"std": [0.0, *std[1:]]})
    with pytest.raises(CheckpointError, match="standard deviation of feature 0 is 0"):
        fir_memory.load(vector_knn_file)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ({"std": None}, "mean without std"),
        ({"standardize": False}, "'standardize' is false"),
        ({"mean": [1.0, 2.0]}, "'mean' must be a list of 5 numbers"),
        ({"mean": [1e300] * 5}, "'mean' holds values that are not finite"),
        ({"bogus": 1}, "'bogus', which the vector encoder does not have"),
    ],
)
def test_a_vector_encoders_statistics_are_checked(vector_knn_file, edit, message):
    forge(vector_knn_file, encoder=edit)
    with pytest.raises(CheckpointError, match=message):
        fir_memory.load(vector_knn_file)


# -- the keyed signature -------------------------------------------------------------------------


def test_a_signed_checkpoint_loads_with_its_key_only(tmp_path, views):
    memory = fir_memory.create("knn", k=3)
    memory.fit(views, seed=0)
    signed, unsigned = tmp_path / "signed.safetensors", tmp_path / "unsigned.safetensors"
    memory.save(signed, key=KEY)
    memory.save(unsigned)
    fear = memory.fear(views.obs)
    assert np.array_equal(fir_memory.load(signed, key=KEY).fear(views.obs), fear)
    assert np.array_equal(fir_memory.load(signed).fear(views.obs), fear)  # the digest still checks damage
    assert np.array_equal(type(memory).load(signed, key=bytearray(KEY)).fear(views.obs), fear)
    with pytest.raises(SignatureError, match="not signed with this key"):
        fir_memory.load(signed, key=b"another key of 32 bytes, really!")
    with pytest.raises(SignatureError, match="is not signed, but a key was given"):
        fir_memory.load(unsigned, key=KEY)


def test_an_edited_signed_checkpoint_is_refused_with_the_key(tmp_path, views):
    memory = fir_memory.create("knn", k=3)
    memory.fit(views, seed=0)
    path = tmp_path / "signed.safetensors"
    memory.save(path, key=KEY)
    values = read(path)[1]["values"].clone()
    values[:] = 0.0  # fear nothing
    forge(path, tensors={"values": values})  # a valid memory, its digest recomputed
    assert np.all(fir_memory.load(path).fear(views.obs) == 0.0)  # without the key: undetectable
    with pytest.raises(SignatureError, match="not signed with this key"):
        fir_memory.load(path, key=KEY)
    forge(path, metadata={"format_version": "1", "sha256": None}, rehash=False)
    with pytest.raises(SignatureError, match="not signed"):
        fir_memory.load(path, key=KEY, allow_old_format=True)


@pytest.mark.parametrize(
    ("key", "error"), [("a str key of more than 16", ArgumentTypeError), (b"short", InvalidArgumentError)]
)
def test_a_bad_key_is_refused(tmp_path, views, key, error):
    memory = fir_memory.create("knn", k=3)
    memory.fit(views, seed=0)
    with pytest.raises(error, match="key must be"):
        memory.save(tmp_path / "m.safetensors", key=key)
    memory.save(tmp_path / "m.safetensors")
    with pytest.raises(error, match="key must be"):
        fir_memory.load(tmp_path / "m.safetensors", key=key)


# -- nam --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def nam_bytes(tmp_path_factory, views):
    memory = fir_memory.create("nam", episodes=2, calibration_episodes=1, write_probability=0.5)
    memory.fit(views, seed=0)
    memory.append(views.obs[:5], views.labels[:5])  # the class mass and read-out as appends leave them
    path = tmp_path_factory.mktemp("nam") / "nam.safetensors"
    memory.save(path)
    return path.read_bytes(), memory.fear(views.obs)


@pytest.fixture
def nam_file(tmp_path, nam_bytes, views):
    path = tmp_path / "nam.safetensors"
    path.write_bytes(nam_bytes[0])
    assert np.array_equal(fir_memory.load(path).fear(views.obs), nam_bytes[1])  # intact: it loads
    return path


@pytest.mark.parametrize("mass", [[-1e15, 3.0], [-1.0, 3.0], [3.0, -0.5]])
def test_nam_class_mass_must_count_writes(nam_file, mass):
    forge(nam_file, tensors={"class_mass": torch.tensor(mass)})
    with pytest.raises(CheckpointError, match="'class_mass'"):
        fir_memory.load(nam_file)


def test_nam_readout_must_derive_from_the_memory(nam_file):
    _, tensors = read(nam_file)
    memory = tensors["memory"].clone()
    memory[1] = -memory[1]  # the avoid row flipped: the read-out folded from the old one would lie
    forge(nam_file, tensors={"memory": memory})
    with pytest.raises(CheckpointError, match="'readout_weight' differs from the read-out"):
        fir_memory.load(nam_file)
    bias = read(nam_file)[1]["readout_bias"].clone()
    bias[-1] += 3.0
    forge(nam_file, tensors={"memory": tensors["memory"], "readout_bias": bias})
    with pytest.raises(CheckpointError, match="'readout_bias' differs from the read-out"):
        fir_memory.load(nam_file)


# -- hopfield ----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def hopfield_bytes(tmp_path_factory, views):
    memory = fir_memory.create("hopfield", episodes=2)
    memory.fit(views, seed=0)
    memory.append(views.obs[:3], np.ones(3, dtype=np.int64))  # class terms refreshed by the save
    path = tmp_path_factory.mktemp("hopfield") / "hopfield.safetensors"
    memory.save(path)
    return path.read_bytes(), memory.fear(views.obs)


@pytest.fixture
def hopfield_file(tmp_path, hopfield_bytes, views):
    path = tmp_path / "hopfield.safetensors"
    path.write_bytes(hopfield_bytes[0])
    assert np.array_equal(fir_memory.load(path).fear(views.obs), hopfield_bytes[1])  # intact: it loads
    return path


def test_hopfield_class_terms_derive_from_the_labels(hopfield_file):
    _, tensors = read(hopfield_file)
    forge(hopfield_file, tensors={"bias": torch.zeros_like(tensors["bias"])})
    with pytest.raises(CheckpointError, match="'bias' holds 0 for pattern 0; expected -log of its class"):
        fir_memory.load(hopfield_file)
    forge(hopfield_file, tensors={"bias": tensors["bias"]}, config={"balance": "none"})  # config edited
    with pytest.raises(CheckpointError, match="'bias' holds .*; expected 0 \\(balance 'none'\\)"):
        fir_memory.load(hopfield_file)


def test_hopfield_keys_have_length_beta(hopfield_file):
    _, tensors = read(hopfield_file)
    keys = tensors["keys_t"].clone()
    keys[:, 4] *= 3.0
    forge(hopfield_file, tensors={"keys_t": keys})
    with pytest.raises(CheckpointError, match="stored pattern 4 of 'keys_t' has length .*; expected beta"):
        fir_memory.load(hopfield_file)


@pytest.mark.parametrize("scale", [1e3, -1e3])
def test_hopfield_beta_must_be_a_float32_number(hopfield_file, scale):
    forge(hopfield_file, tensors={"log_beta_scale": torch.tensor(scale)})
    with pytest.raises(CheckpointError, match="'log_beta_scale'"):
        fir_memory.load(hopfield_file)


# -- ntm -----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ntm_bytes(tmp_path_factory, views):
    files = {}
    for slots in (None, 4):
        memory = fir_memory.create("ntm", episodes=2, slots=slots)
        memory.fit(views, seed=0)
        memory.append(views.obs[:3], views.labels[:3])
        path = tmp_path_factory.mktemp("ntm") / "ntm.safetensors"
        memory.save(path)
        files[slots] = (path.read_bytes(), memory.fear(views.obs))
    return files


@pytest.fixture(params=[None, 4], ids=["one-slot-per-example", "4-slots"])
def ntm_file(request, tmp_path, ntm_bytes, views):
    raw, fear = ntm_bytes[request.param]
    path = tmp_path / "ntm.safetensors"
    path.write_bytes(raw)
    assert np.array_equal(fir_memory.load(path).fear(views.obs), fear)  # intact: it loads
    return path


@pytest.mark.parametrize("value", [-0.5, 1e6])
def test_ntm_usage_is_a_decayed_count(ntm_file, value):
    usage = read(ntm_file)[1]["usage"].clone()
    usage[0] = value
    forge(ntm_file, tensors={"usage": usage})
    with pytest.raises(CheckpointError, match="'usage' holds values .*expected decayed write counts"):
        fir_memory.load(ntm_file)


def test_ntm_readout_derives_from_the_written_slots(ntm_file):
    _, tensors = read(ntm_file)
    memory = tensors["memory"].clone()
    memory[0] = -memory[0]
    forge(ntm_file, tensors={"memory": memory})
    with pytest.raises(CheckpointError, match="'slot_keys' differs from what the written slots"):
        fir_memory.load(ntm_file)
    labels = tensors["label_memory"].clone()
    labels[0] = 1 - labels[0]
    forge(ntm_file, tensors={"memory": tensors["memory"], "label_memory": labels})
    with pytest.raises(CheckpointError, match="'slot_readout' differs from what the written slots"):
        fir_memory.load(ntm_file)


def test_ntm_with_one_slot_per_example_writes_every_slot(ntm_bytes, tmp_path):
    path = tmp_path / "ntm.safetensors"
    path.write_bytes(ntm_bytes[None][0])
    written = read(path)[1]["written"].clone()
    written[-1] = False
    forge(path, tensors={"written": written})
    with pytest.raises(CheckpointError, match="'written' marks 1 of \\d+ slots unwritten"):
        fir_memory.load(path)


@pytest.mark.parametrize("field", ["sha256", "hmac_sha256"])
def test_a_digest_or_signature_that_is_not_hex_is_refused(tmp_path, views, field):
    memory = fir_memory.create("knn", k=3)
    memory.fit(views, seed=0)
    path = tmp_path / "m.safetensors"
    memory.save(path, key=KEY)
    forge(path, metadata={field: "é" * 64}, rehash=False)
    with pytest.raises(CheckpointError, match="digest" if field == "sha256" else "not signed with this key"):
        fir_memory.load(path, key=KEY)


def test_knn_popcounts_are_checked_in_a_large_memory(knn_file):
    _, tensors = read(knn_file)
    copies = 9000 // len(tensors["values"]) + 1
    large = {
        name: tensors[name].repeat(copies, *([1] * (tensors[name].ndim - 1)))
        for name in ("packed", "popcounts", "values")
    }
    forge(knn_file, tensors=large)
    assert fir_memory.load(knn_file).stored_count() > 9000  # consistent: it loads
    popcounts = large["popcounts"].clone()
    popcounts[8999] = -3
    forge(knn_file, tensors={"popcounts": popcounts})
    with pytest.raises(CheckpointError, match="'popcounts' holds -3 for row 8999"):
        fir_memory.load(knn_file)


def test_a_checkpoint_marked_unfitted_is_refused(knn_file):
    forge(knn_file, metadata={"fitted": "false"})
    with pytest.raises(CheckpointError, match="'fitted' is false; expected true"):
        fir_memory.load(knn_file)


def test_a_checkpoint_without_a_tensor_its_backend_reads_names_it(knn_file):
    metadata, tensors = read(knn_file)
    del tensors["values"]
    metadata["sha256"] = checkpoint.digest(metadata, tensors)
    save_file(tensors, knn_file, metadata=metadata)
    with pytest.raises(CheckpointError, match="lacks tensor 'values', which backend 'knn'"):
        fir_memory.load(knn_file)
