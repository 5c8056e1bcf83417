"""Property-based tests (issue 14): generated input either gives a valid result or a FirMemoryError.

Hypothesis drives the four doors through which outside data enters the library:
``FearMemory.fear`` (observations), ``PhobiaDataset.load`` (``.npz`` files),
``fir_memory.load`` (checkpoints) and the backend spec parser (with ``create``).
Nothing else may escape: no ``IndexError``, ``TypeError``, ``RecursionError`` or
numpy ``ValueError``, and no result outside its contract. A FirMemoryError is an
acceptable outcome only for input that is not valid: a valid observation must be scored
and an intact checkpoint must load, so that a door which refuses everything fails here.
"""

from __future__ import annotations

import io
import json
import os
import string
import struct
import warnings
import zipfile

import numpy as np
import pytest
import safetensors.torch
import torch
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import fir_memory
from fir_memory import checkpoint
from fir_memory.dataset import PhobiaDataset
from fir_memory.errors import FirMemoryError
from fir_memory.minigrid.collection import collect
from fir_memory.specs import BackendSpec, parse_spec

SETTINGS = settings(
    max_examples=int(os.environ.get("FIR_HYPOTHESIS_EXAMPLES", "120")),  # more for a longer hunt
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    database=None,
)

DTYPES = [np.uint8, np.int8, np.int16, np.int32, np.int64, np.uint16, np.uint32, np.uint64,
          np.float16, np.float32, np.float64, np.bool_, np.complex64]  # fmt: skip


@pytest.fixture(scope="module")
def data():
    return collect(8, seed=5)


@pytest.fixture(scope="module")
def memories(data):
    """A MiniGrid kNN, a MiniGrid Hopfield and a vector kNN, fitted."""
    knn = fir_memory.create("knn", k=3)
    knn.fit(data, seed=0)
    hopfield = fir_memory.create("hopfield", episodes=2)
    hopfield.fit(data, seed=0)
    rng = np.random.default_rng(0)
    vectors = PhobiaDataset(rng.normal(size=(24, 5)).astype(np.float32), np.arange(24) % 2)
    vector = fir_memory.create("knn", encoder="vector")
    vector.fit(vectors, seed=0)
    return {"knn": knn, "hopfield": hopfield, "vector": vector}


@st.composite
def arrays(draw):
    """Arrays of any of DTYPES, shaped like MiniGrid views (often) or anything, with small or any values."""
    dtype = np.dtype(draw(st.sampled_from(DTYPES)))
    shape = draw(
        st.one_of(
            st.just((7, 7, 3)),
            st.tuples(st.integers(0, 5), st.just(7), st.just(7), st.just(3)),
            st.tuples(st.integers(1, 3), st.just(7), st.just(7), st.just(3)),
            st.tuples(st.integers(0, 5), st.integers(1, 7)),
            st.integers(1, 7).map(lambda n: (n,)),
            hnp.array_shapes(min_dims=0, max_dims=5, min_side=0, max_side=5),
        )
    )
    if dtype.kind in "iu" and draw(st.booleans()):
        elements = st.integers(0, 12)  # mostly valid MiniGrid codes
    else:
        elements = hnp.from_dtype(dtype)
    return draw(hnp.arrays(dtype, shape, elements=elements))


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=12,
)

observations = st.one_of(
    arrays(),
    arrays().map(lambda a: a.tolist()),
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    st.dictionaries(st.text(max_size=6), json_values, max_size=3),
)


def _valid_fear(fear, obs):
    if isinstance(fear, float):
        assert 0.0 <= fear <= 1.0
        return
    assert isinstance(fear, np.ndarray) and fear.dtype == np.float32 and fear.ndim == 1
    assert np.all((fear >= 0.0) & (fear <= 1.0))
    if obs is not None:
        assert len(fear) == len(obs)


CODE_LIMITS = (11, 6, 3)  # MiniGrid's object, colour and state codes
VIEW_DTYPES = [np.uint8, np.int8, np.int16, np.int32, np.int64, np.uint16, np.uint32]
VECTOR_DTYPES = [np.int8, np.int16, np.int32, np.int64, np.uint8, np.float16, np.float32, np.float64]


def _is_valid(obs, which) -> bool:
    """Whether obs is an observation the memory must score (a deliberately narrow notion).

    MiniGrid memories: integer codes (uint8, signed, or unsigned up to 32 bits), shape
    (7, 7, 3) or (B, 7, 7, 3), every channel within its code range. The vector memory: real
    numbers of shape (5,) or (B, 5), finite in float32. As an array, a tensor or a regular
    nested list.
    """
    if isinstance(obs, torch.Tensor):
        obs = obs.numpy()
    elif isinstance(obs, list):
        try:
            obs = np.asarray(obs)
        except ValueError:
            return False
    if not isinstance(obs, np.ndarray):
        return False
    if which == "vector":
        if obs.dtype not in VECTOR_DTYPES or obs.ndim not in (1, 2) or obs.shape[-1] != 5:
            return False
        with np.errstate(over="ignore"):
            return bool(np.isfinite(obs.astype(np.float32)).all())
    if obs.dtype not in VIEW_DTYPES or obs.ndim not in (3, 4) or obs.shape[-3:] != (7, 7, 3):
        return False
    return all(((obs[..., c] >= 0) & (obs[..., c] < CODE_LIMITS[c])).all() for c in range(3))


def _fear(memory, obs, which):
    """The fear of obs: valid observations must be scored, others may give a FirMemoryError."""
    if _is_valid(obs, which):
        return memory.fear(obs)  # no exception is an acceptable outcome here
    try:
        return memory.fear(obs)
    except FirMemoryError:
        return None


@st.composite
def valid_observations(draw, which):
    """Observations that _is_valid accepts, as arrays, tensors or nested lists."""
    if which == "vector":
        dtype = np.dtype(draw(st.sampled_from(VECTOR_DTYPES)))
        shape = draw(st.one_of(st.just((5,)), st.tuples(st.integers(0, 4), st.just(5))))
        if dtype.kind == "f":
            elements = st.floats(-1e4, 1e4, width=min(32, dtype.itemsize * 8))
        else:
            elements = hnp.from_dtype(dtype)
        obs = draw(hnp.arrays(dtype, shape, elements=elements))
    else:
        dtype = np.dtype(draw(st.sampled_from(VIEW_DTYPES)))
        shape = draw(
            st.one_of(st.just((7, 7, 3)), st.tuples(st.integers(0, 4), st.just(7), st.just(7), st.just(3)))
        )
        channels = [
            draw(hnp.arrays(dtype, shape[:-1], elements=st.integers(0, limit - 1))) for limit in CODE_LIMITS
        ]
        obs = np.stack(channels, axis=-1)
    form = draw(st.sampled_from(["array", "tensor", "list"]))
    if form == "tensor":
        return torch.from_numpy(obs)
    if form == "list" and obs.size:  # an empty batch as a list ([]) has lost its shape
        return obs.tolist()
    return obs


WALLED_VIEW = np.zeros((7, 7, 3), dtype=np.uint8)
WALLED_VIEW[..., 0] = 2  # walls everywhere


@SETTINGS
@given(obs=observations, which=st.sampled_from(["knn", "hopfield", "vector"]), as_tensor=st.booleans())
@example(obs=WALLED_VIEW, which="knn", as_tensor=False)
@example(obs=np.stack([WALLED_VIEW, np.ones_like(WALLED_VIEW)]), which="hopfield", as_tensor=True)
@example(obs=np.linspace(-1, 1, 10).reshape(2, 5), which="vector", as_tensor=False)
def test_fear_gives_valid_fear_or_a_firmemoryerror(memories, obs, which, as_tensor):
    if as_tensor and isinstance(obs, np.ndarray):
        try:
            obs = torch.from_numpy(obs)
        except TypeError:
            pass  # a dtype torch does not take: keep the array
    fear = _fear(memories[which], obs, which)
    if fear is not None:
        _valid_fear(fear, None)


@SETTINGS
@given(data=st.data(), which=st.sampled_from(["knn", "hopfield", "vector"]))
def test_fear_of_valid_observations_is_valid_fear(memories, data, which):
    obs = data.draw(valid_observations(which))
    assert _is_valid(obs, which)
    fear = memories[which].fear(obs)  # raising on a valid observation fails the test
    single = np.ndim(obs) == (1 if which == "vector" else 3)
    if single:
        assert isinstance(fear, float)
    _valid_fear(fear, None if single else obs)


@pytest.mark.parametrize(
    ("which", "obs"), [("knn", [[1, 2], [3]]), ("vector", [[0.0], [1.0, 2.0]]), ("vector", ["a"])]
)
def test_fear_of_ragged_or_text_lists_is_an_observation_error(memories, which, obs):
    with pytest.raises(FirMemoryError):
        memories[which].fear(obs)


# -- PhobiaDataset.load ---------------------------------------------------------------------


def _npz_bytes(members):
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, array in members.items():
            with archive.open(f"{name}.npy", "w") as member:
                np.lib.format.write_array(member, array, allow_pickle=False)
    return buffer.getvalue()


@st.composite
def datasets(draw):
    """Bytes of an .npz: members from obs, labels and meta (and stray ones), of any content.

    Half of them hold well-formed views and labels, so that the meta and the sizes are
    what is tried; a few are cut short.
    """
    members = {}
    if draw(st.booleans()):
        count = draw(st.integers(0, 6))
        members["obs"] = np.zeros((count, 7, 7, 3), dtype=np.uint8)
        members["labels"] = draw(
            st.one_of(
                hnp.arrays(np.int64, count, elements=st.integers(0, 1)),
                hnp.arrays(np.float64, count),
                st.just(np.array(["x"] * count)),
            )
        )
        members["meta"] = np.array(json.dumps(draw(json_values)))
    else:
        names = draw(st.sets(st.sampled_from(["obs", "labels", "meta", "extra"]), max_size=4))
        for name in names:
            if name == "meta" and draw(st.booleans()):
                members[name] = np.array(draw(st.text(max_size=20)))
            else:
                members[name] = draw(arrays())
    raw = _npz_bytes(members)
    cut = draw(st.one_of(st.none(), st.none(), st.integers(0, len(raw))))
    return raw if cut is None else raw[:cut]


@SETTINGS
@given(raw=st.one_of(datasets(), st.binary(max_size=300)))
def test_phobia_dataset_load_gives_a_dataset_or_a_firmemoryerror(tmp_path, raw):
    path = tmp_path / "data.npz"
    path.write_bytes(raw)
    try:
        loaded = PhobiaDataset.load(path)
    except FirMemoryError:
        return
    assert isinstance(loaded, PhobiaDataset) and isinstance(loaded.meta, dict)
    assert loaded.obs.ndim >= 2 and loaded.labels.shape == (len(loaded.obs),)
    assert np.isin(loaded.labels, (0, 1)).all()


# -- fir_memory.load ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def saved(tmp_path_factory, memories):
    folder = tmp_path_factory.mktemp("saved")
    files = {}
    for name in ("knn", "hopfield", "vector"):
        path = folder / f"{name}.safetensors"
        memories[name].save(path)
        files[name] = path.read_bytes()
    return files


def _split(raw):
    """Metadata and tensors of checkpoint bytes."""
    (length,) = struct.unpack("<Q", raw[:8])
    metadata = json.loads(raw[8 : 8 + length])["__metadata__"]
    return metadata, safetensors.torch.load(raw)


@st.composite
def checkpoints(draw, saved):
    """Bytes of a checkpoint, damaged at random or with header fields set to generated JSON."""
    raw = saved[draw(st.sampled_from(sorted(saved)))]
    how = draw(st.sampled_from(["intact", "flip", "truncate", "header", "config"]))
    if how == "intact":
        return raw
    if how == "flip":
        data = bytearray(raw)
        for _ in range(draw(st.integers(1, 4))):
            data[draw(st.integers(0, len(data) - 1))] ^= draw(st.integers(1, 255))
        return bytes(data)
    if how == "truncate":
        return raw[: draw(st.integers(0, len(raw) - 1))]
    metadata, tensors = _split(raw)
    if how == "header":
        field = draw(st.sampled_from(["backend", "config", "encoder", "fitted", "format_version"]))
        metadata[field] = draw(st.text(max_size=8)) if field == "backend" else json.dumps(draw(json_values))
    else:
        config = json.loads(metadata["config"])
        field = draw(st.sampled_from(sorted(config) + ["bogus"]))
        config[field] = draw(json_values)
        metadata["config"] = json.dumps(config)
    if draw(st.booleans()) and hasattr(checkpoint, "digest"):
        metadata["sha256"] = checkpoint.digest(metadata, tensors)  # as a deliberate edit would
    return safetensors.torch.save(tensors, metadata=metadata)


@SETTINGS
@given(data=st.data())
def test_load_gives_a_working_memory_or_a_firmemoryerror(tmp_path, saved, data):
    raw = data.draw(checkpoints(saved))
    path = tmp_path / "memory.safetensors"
    path.write_bytes(raw)
    if raw in saved.values():  # an intact checkpoint must load, and its memory must give fear
        memory = fir_memory.load(path)
        assert memory.fitted
    else:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a header edit may warn on its way to being refused
                memory = fir_memory.load(path)
        except FirMemoryError:
            return
    assert isinstance(memory, fir_memory.FearMemory)
    if memory.fitted and memory.config.encoder == "minigrid":
        _valid_fear(memory.fear(np.zeros((2, 7, 7, 3), dtype=np.uint8)), None)
    elif memory.fitted and memory.config.encoder == "vector" and memory.encoder.feature_dim == 5:
        _valid_fear(memory.fear(np.zeros((2, 5), dtype=np.float32)), None)


# -- the spec parser -----------------------------------------------------------------------------

FIELDS = ["k", "kernel", "metric", "delta", "focus_sigma", "encoder", "channels", "beta", "mode",
          "projection", "projection_dim", "update_steps", "hazards", "name", "episodes", "x"]  # fmt: skip

values = st.one_of(
    st.integers(-5, 70).map(str),
    st.sampled_from(
        [
            "inf",
            "-inf",
            "nan",
            "1e999",
            "none",
            "None",
            "null",
            "true",
            "false",
            "l2",
            "cosine",
            "static",
            "lava+ball",
            "'quoted'",
            "",
            "10000000000",
        ]
    ),  # fmt: skip
    st.floats(allow_nan=True).map(repr),
    st.text(alphabet=string.printable, max_size=6),
)


@st.composite
def spec_texts(draw):
    if draw(st.booleans()):
        return draw(st.text(max_size=30))
    name = draw(st.sampled_from(["knn", "hopfield", "oracle", "knnn", "Knn", "", "9x"]))
    pairs = draw(st.lists(st.tuples(st.sampled_from(FIELDS), values), max_size=3))
    inner = ",".join(f"{field}={value}" for field, value in pairs)
    return f"{name}[{inner}]" if pairs or draw(st.booleans()) else name


@SETTINGS
@given(text=spec_texts())
def test_a_spec_parses_and_builds_or_gives_a_firmemoryerror(text):
    try:
        spec = parse_spec(text)
    except FirMemoryError:
        return
    assert isinstance(spec, BackendSpec) and isinstance(spec.config, dict)
    assume(spec.name in ("knn", "hopfield", "oracle", "knnn"))
    try:
        memory = fir_memory.create(spec.name, **spec.config)
    except FirMemoryError:
        return
    assert isinstance(memory, fir_memory.FearMemory)
    for field, value in memory.config.to_dict().items():
        if isinstance(value, float):
            assert np.isfinite(value), field
