"""Bounded settings and inputs, and only library errors (issue 28, points 3 and 4).

Each test names the point of the issue it pins down; each fails without its fix (a raw
numpy or torch exception, a silent truncation, or an input accepted that should not be).
"""

from __future__ import annotations

import math
import os
import struct
import threading
import time
import types
import warnings
import zipfile

import numpy as np
import pytest
import torch

import fir_memory
from fir_memory.config import MemoryConfig
from fir_memory.dataset import PhobiaDataset
from fir_memory.errors import (
    ArgumentTypeError,
    ConfigError,
    DataError,
    InvalidArgumentError,
    ObservationError,
)
from fir_memory.memory import Examples
from fir_memory.testing.wrappers import NearestView
from fir_memory.training import EpisodicConfig, train_episodes


@pytest.fixture(scope="module")
def knn(small_phobia):
    memory = fir_memory.create("knn")
    memory.fit(small_phobia)
    return memory


@pytest.fixture(scope="module")
def vector_knn():
    rng = np.random.default_rng(0)
    memory = fir_memory.create("knn", encoder="vector")
    memory.fit(PhobiaDataset(rng.random((16, 4)).astype(np.float32), np.array([0, 1] * 8)))
    return memory


# -- 4. learning rates and positive floats ---------------------------------------------------


@pytest.mark.parametrize(
    ("spec", "field", "value"),
    [
        ("hopfield", "learning_rate", 3e38),  # a raw RuntimeError from Adam today
        ("nam", "learning_rate", 1e30),  # fears 0.5 everywhere today
        ("ntm", "learning_rate", 1e30),
        ("nam", "calibration_learning_rate", 1e30),
        ("knn", "delta", 1e-45),  # > 0, but 0 in float32
        ("knn", "bandwidth", 1e-45),
        ("hopfield", "beta", 1e-45),
        ("nam", "scale", 1e-45),
        ("ntm", "max_strength", 1e-45),
        ("hopfield", "max_grad_norm", 1e-45),
        ("knn", "focus_sigma", 1e-45),
    ],
)
def test_4_float_fields_are_bounded_as_float32_sees_them(spec, field, value):
    with pytest.raises(ConfigError, match=field) as caught:
        fir_memory.create(spec, **{field: value})
    assert caught.value.field == field


@pytest.mark.parametrize(
    ("value", "expected"),
    [(1e6, "from 0 to 10"), (10.5, "from 0 to 10"), (-0.1, "from 0 to 10"), (float("inf"), "finite")],
)
@pytest.mark.parametrize("spec", ["hopfield", "nam", "ntm"])
def test_4_weight_decay_is_bounded(spec, value, expected):
    with pytest.raises(ConfigError, match=rf"weight_decay.*{expected}") as caught:
        fir_memory.create(spec, weight_decay=value)
    assert caught.value.field == "weight_decay"


def test_4_learning_rates_up_to_one_and_smallest_normals_are_still_taken():
    assert fir_memory.create("ntm", weight_decay=10.0).config.weight_decay == 10.0
    assert fir_memory.create("hopfield", learning_rate=1.0).config.learning_rate == 1.0
    assert fir_memory.create("knn", delta=1.2e-38).config.delta == 1.2e-38


def _examples(n: int = 16) -> Examples:
    rng = torch.Generator().manual_seed(0)
    return Examples(torch.rand(n, 3, generator=rng), torch.tensor([0, 1] * (n // 2)))


def test_4_a_fit_whose_fear_turns_nan_fails_naming_the_backend_and_the_learning_rate():
    weight = torch.nn.Parameter(torch.zeros(1))
    calls = []

    def forward(support_x, support_y, query_x):  # NaN from the fourth episode on
        calls.append(1)
        fear = torch.sigmoid(query_x.sum(dim=1) * weight)
        return fear * math.nan if len(calls) >= 4 else fear

    config = EpisodicConfig(encoder="vector", episodes=50, learning_rate=0.3)
    with pytest.raises(
        ConfigError,
        match=r"probe memory diverged at episode 4 of 50: its fear became NaN.*smaller one \(e.g. 0.03\)",
    ) as caught:
        train_episodes(forward, [weight], _examples(), _examples(0), config, name="probe")
    assert caught.value.field == "learning_rate"


def test_4_a_fit_whose_parameters_turn_nan_fails_even_if_its_fear_looks_finite():
    weight = torch.nn.Parameter(torch.zeros(1))
    calls = []

    def forward(support_x, support_y, query_x):
        calls.append(1)
        if len(calls) == 3:
            with torch.no_grad():
                weight.fill_(math.inf)
        return torch.sigmoid(query_x.sum(dim=1) * torch.nan_to_num(weight, posinf=0.0))

    config = EpisodicConfig(encoder="vector", episodes=20, eval_every=5, learning_rate=1e-3)
    with pytest.raises(ConfigError, match="parameters became NaN or infinite"):
        train_episodes(forward, [weight], _examples(), _examples(0), config, name="probe")


def test_4_a_real_backend_names_itself_when_its_training_diverges(small_phobia, monkeypatch):
    memory = fir_memory.create("hopfield", episodes=5)
    episode = memory.episode
    monkeypatch.setattr(memory, "episode", lambda *args: episode(*args) * math.nan)
    with pytest.raises(ConfigError, match="the hopfield memory diverged at episode 1"):
        memory.fit(small_phobia)


def test_4_a_diverging_second_phase_names_its_own_learning_rate(small_phobia, monkeypatch):
    memory = fir_memory.create("nam", episodes=2, calibration_episodes=3)
    episode = memory.episode

    def calibrating_to_nan(self, *args):  # NaN only once the keys are frozen for the calibration
        fear = episode(*args)
        frozen = not any(p.requires_grad for p in self.key.parameters())
        return fear * math.nan if frozen else fear

    monkeypatch.setattr(memory, "episode", types.MethodType(calibrating_to_nan, memory))
    with pytest.raises(
        ConfigError, match="nam memory diverged.*Its calibration_learning_rate 0.05"
    ) as caught:
        memory.fit(small_phobia)
    assert caught.value.field == "calibration_learning_rate"


# -- 3. bounded settings -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [("reservoir", 10**10), ("far", 10**9), ("radius", 10**9)],  # 1.34 TiB and 137 GiB today
)
def test_3_experience_settings_bound_what_they_allocate(field, value):
    from fir_memory.forms.experience import ExperienceSettings

    values = {field: value, "far": max(value, 4)} if field == "radius" else {field: value}
    with pytest.raises(ConfigError, match=f"{field} must be at most") as caught:
        ExperienceSettings(**values)
    assert caught.value.field == field
    assert ExperienceSettings(reservoir=1_000_000, far=10_000).reservoir == 1_000_000


# -- 3. bounded dataset files ------------------------------------------------------------------


def _load_in_thread(path):
    """PhobiaDataset.load(path) in a daemon thread: (finished, error) after at most 20 s."""
    outcome = {}

    def run():
        try:
            PhobiaDataset.load(path)
        except BaseException as error:  # noqa: BLE001  (reported to the test)
            outcome["error"] = error

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(20)
    return not thread.is_alive(), outcome.get("error")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_3_a_fifo_is_refused_at_once_not_read_forever(tmp_path):
    fifo = tmp_path / "fifo.npz"
    os.mkfifo(fifo)
    finished, error = _load_in_thread(fifo)
    if not finished:  # release the reader that hangs, so that the suite goes on
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
    assert finished, "load blocked on a FIFO"
    assert isinstance(error, DataError) and "not a regular file" in str(error)


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero here")
def test_3_a_device_is_refused_not_read_until_memory_runs_out():
    finished, error = _load_in_thread("/dev/zero")
    assert finished
    assert isinstance(error, DataError) and "not a regular file" in str(error)


def test_3_an_archive_of_many_members_is_refused_before_its_directory_is_read(tmp_path):
    member = tmp_path / "tiny.npy"
    np.save(member, np.zeros(1, np.uint8))
    path = tmp_path / "many.npz"
    with zipfile.ZipFile(path, "w") as archive:
        for index in range(1000):
            archive.write(member, f"a{index}.npy")
    start = time.perf_counter()
    with pytest.raises(DataError, match="holds 1,000 arrays"):
        PhobiaDataset.load(path)
    assert time.perf_counter() - start < 1.0


def test_3_a_zip64_archive_is_counted_from_its_zip64_record(tmp_path):
    # The end records of an archive claiming 100,000 members (as 100,000 tiny arrays would).
    record = b"PK\x06\x06" + struct.pack("<QHHIIQQQQ", 44, 45, 45, 0, 0, 100_000, 100_000, 5_000_000, 0)
    locator = b"PK\x06\x07" + struct.pack("<IQI", 0, 0, 1)
    end = b"PK\x05\x06" + struct.pack("<HHHHIIH", 0, 0, 0xFFFF, 0xFFFF, 0xFFFFFFFF, 0xFFFFFFFF, 0)
    path = tmp_path / "zip64.npz"
    path.write_bytes(record + locator + end)
    with pytest.raises(DataError, match="holds 100,000 arrays"):
        PhobiaDataset.load(path)


def test_3_a_file_larger_than_max_bytes_is_refused_before_it_is_read(tmp_path, small_phobia):
    path = tmp_path / "data.npz"
    small_phobia.save(path)
    with pytest.raises(DataError, match="more than max_bytes"):
        PhobiaDataset.load(path, max_bytes=os.path.getsize(path) - 1)
    with pytest.raises(DataError, match="max_bytes must be a positive integer"):
        PhobiaDataset.load(path, max_bytes=0)
    assert len(PhobiaDataset.load(path)) == len(small_phobia)


# -- 4. saving datasets, and paths that are not paths ----------------------------------------


@pytest.mark.parametrize(
    ("meta", "why"),
    [({"when": object()}, "not JSON serializable"), ({"score": math.nan}, "Out of range float")],
)
def test_4_dataset_meta_that_is_not_json_is_refused_before_anything_is_written(tmp_path, meta, why):
    data = PhobiaDataset(np.zeros((2, 3), np.float32), np.array([0, 1]), meta)
    path = tmp_path / "data.npz"
    with pytest.raises(DataError, match=f"meta must be JSON-ready.*{why}"):
        data.save(path)
    assert not path.exists()


def test_4_saving_a_dataset_into_a_folder_or_a_missing_folder_names_the_folder(tmp_path):
    data = PhobiaDataset(np.zeros((2, 3), np.float32), np.array([0, 1]))
    with pytest.raises(DataError, match="is a folder"):
        data.save(tmp_path)
    with pytest.raises(DataError, match="folder .*missing.* does not exist"):
        data.save(tmp_path / "missing" / "data.npz")


@pytest.mark.parametrize("path", [123, None])
def test_4_a_path_that_is_not_a_path_is_a_library_error(path):
    data = PhobiaDataset(np.zeros((2, 3), np.float32), np.array([0, 1]))
    for call in (lambda: PhobiaDataset.load(path), lambda: data.save(path), lambda: fir_memory.load(path)):
        with pytest.raises(ArgumentTypeError, match="expected a path"):
            call()


# -- 4. observations that torch or numpy cannot take ------------------------------------------


def _views(small_phobia):
    return torch.as_tensor(small_phobia.obs[:2])


TENSORS = {
    "bfloat16": lambda t: t.to(torch.bfloat16),
    "sparse": lambda t: t.to_sparse(),
    "sparse_csr": lambda t: t.reshape(len(t), -1).to_sparse_csr(),
    "meta": lambda t: torch.empty(t.shape, dtype=t.dtype, device="meta"),
    "quantized": lambda t: torch.quantize_per_tensor(t.float(), 0.1, 0, torch.quint8),
    "nested": lambda t: torch.nested.nested_tensor(list(t)),
}


@pytest.mark.filterwarnings("ignore::UserWarning")  # torch: nested, CSR and quantized tensors are betas
@pytest.mark.parametrize("kind", TENSORS)
def test_4_minigrid_fear_of_tensors_without_plain_integer_codes_is_an_observation_error(
    knn, small_phobia, kind
):
    obs = TENSORS[kind](_views(small_phobia))
    with pytest.raises(ObservationError, match="expected"):
        knn.fear(obs)


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("kind", [kind for kind in TENSORS if kind != "bfloat16"])
def test_4_vector_fear_of_tensors_without_plain_dense_numbers_is_an_observation_error(vector_knn, kind):
    obs = TENSORS[kind](torch.rand(2, 4))
    with pytest.raises(ObservationError, match="expected a"):
        vector_knn.fear(obs)


def test_4_bfloat16_vectors_are_numbers_and_are_feared_as_float32(vector_knn):
    vectors = torch.rand(3, 4).to(torch.bfloat16)
    assert np.array_equal(vector_knn.fear(vectors), vector_knn.fear(vectors.float()))


@pytest.mark.parametrize("dtype", ["datetime64[s]", "timedelta64[s]", np.longdouble])
def test_4_arrays_of_dtypes_torch_cannot_hold_are_observation_errors(knn, vector_knn, dtype):
    if np.dtype(dtype).kind == "f" and np.dtype(dtype).itemsize <= 8:
        pytest.skip("longdouble is double precision here")
    with pytest.raises(ObservationError, match=r"dtype (datetime64|timedelta64|float\d+)"):
        vector_knn.fear(np.zeros((2, 4), dtype=dtype))
    with pytest.raises(ObservationError, match=r"dtype (datetime64|timedelta64|float\d+)"):
        knn.fear(np.zeros((2, 7, 7, 3), dtype=dtype))


def test_4_zero_width_vectors_are_refused_in_fit_and_fear(vector_knn):
    memory = fir_memory.create("knn", encoder="vector")
    data = PhobiaDataset(np.zeros((4, 0), np.float32), np.array([0, 1, 0, 1]))
    with pytest.raises(ObservationError, match="at least one feature.*shape \\(4, 0\\)"):
        memory.fit(data)
    with pytest.raises(ObservationError, match="at least one feature"):
        vector_knn.fear(np.zeros((2, 0), np.float32))
    assert vector_knn.fear(np.zeros((0, 4), np.float32)).shape == (0,)  # an empty batch is still fine


# -- 4. seeds and the batch flag -----------------------------------------------------------------


@pytest.mark.parametrize("seed", [2**70, 2**32, 1.5, -1, True, "3"])
def test_4_fit_and_write_refuse_seeds_that_are_not_integers_in_range(small_phobia, seed):
    memory = fir_memory.create("knn")
    with pytest.raises(InvalidArgumentError, match=r"seed must be an integer in \[0, 2\*\*32\)"):
        memory.fit(small_phobia, seed=seed)
    with pytest.raises(InvalidArgumentError, match="seed must be"):
        memory.write(small_phobia, seed=seed)


def test_4_seeds_in_range_numpy_ones_included_fit_as_before(small_phobia):
    reports = [
        fir_memory.create("knn").fit(small_phobia, seed=seed, holdout=0.25)
        for seed in (2**32 - 1, np.int64(5), 5)
    ]
    assert reports[0].seed == 2**32 - 1
    assert reports[1].seed == 5 and type(reports[1].seed) is int
    assert reports[1].heldout_accuracy == reports[2].heldout_accuracy


@pytest.mark.parametrize("flag", ["yes", 1, 0.0, "False"])
def test_4_fear_refuses_a_batch_flag_that_is_not_a_bool(knn, small_phobia, flag):
    with pytest.raises(ArgumentTypeError, match="batch=.*True, False or None"):
        knn.fear(small_phobia.obs[:2], batch=flag)
    with pytest.raises(ArgumentTypeError):
        knn.fear(small_phobia.obs[0], batch=flag)


def test_4_fear_takes_numpy_bools_for_the_batch_flag(knn, small_phobia):
    assert knn.fear(small_phobia.obs[:2], batch=np.bool_(True)).shape == (2,)
    assert isinstance(knn.fear(small_phobia.obs[0], batch=np.False_), float)
    with pytest.raises(ObservationError, match="expects a batch"):
        knn.fear(small_phobia.obs[0], batch=np.True_)


class _ConstantFear(NearestView):
    """Fears everything 0.5, whatever it was shown: a fit that learnt nothing."""

    def score(self, features: torch.Tensor) -> torch.Tensor:
        return torch.full((len(features),), 0.5)


def test_4_a_fit_that_learnt_nothing_warns_naming_the_backend():
    rng = np.random.default_rng(0)
    data = PhobiaDataset(rng.random((8, 3)).astype(np.float32), np.array([0, 1] * 4))
    memory = _ConstantFear(MemoryConfig(encoder="vector"))
    with pytest.warns(fir_memory.FitWarning, match=r"fears all 8 training examples alike \(0\.500\)"):
        memory.fit(data)
    same = PhobiaDataset(np.ones((8, 3), np.float32), np.array([0, 1] * 4))  # nothing to tell apart
    with warnings.catch_warnings():
        warnings.simplefilter("error", fir_memory.FitWarning)
        memory.fit(same)
        NearestView(MemoryConfig(encoder="vector")).fit(data)  # a memory that learnt: no warning
