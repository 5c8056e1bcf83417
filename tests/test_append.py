"""The append path of FearMemory: validation, bookkeeping, clear(), checkpoints, and the growable store."""

import numpy as np
import pytest
import torch
from safetensors import safe_open

import fir_memory
from fir_memory import DataError, FearMemory, MemoryConfig, ObservationError
from fir_memory.dataset import PhobiaDataset
from fir_memory.growable import Growable, append_rows
from fir_memory.memory import Examples


@pytest.fixture
def fitted_knn(phobia_pair):
    memory = fir_memory.create("knn", focus_sigma=1.0)
    memory.fit(phobia_pair[0], heldout=phobia_pair[1])
    return memory


# -- validation ---------------------------------------------------------------------------


def test_append_refuses_bad_observations_and_labels(fitted_knn, phobia_pair):
    obs, labels = phobia_pair[0].obs[:4], phobia_pair[0].labels[:4]
    with pytest.raises(ObservationError, match=r"\(7, 7, 3\)"):
        fitted_knn.append(np.zeros((4, 7, 7), dtype=np.uint8), labels)
    with pytest.raises(DataError, match=r"batch of 4 observations must have shape \(4,\), got shape \(3,\)"):
        fitted_knn.append(obs, labels[:3])
    with pytest.raises(DataError, match=r"shape \(4,\), got shape \(4, 1\)"):
        fitted_knn.append(obs, labels[:, None])
    with pytest.raises(DataError, match=r"0 \(other\) or 1 \(avoid\), found \[0 1 2\]"):
        fitted_knn.append(obs, np.array([0, 1, 2, 1]))
    with pytest.raises(DataError, match="dtype <U5"):
        fitted_knn.append(obs, np.array(["avoid"] * 4))
    with pytest.raises(DataError, match="scalar label"):
        fitted_knn.append(obs[0], labels[:2])
    assert fitted_knn.size == 128  # nothing was written by the refused calls


def test_append_takes_one_observation_with_a_scalar_label_and_tensors(fitted_knn, phobia_pair):
    heldout = phobia_pair[1]
    fitted_knn.append(heldout.obs[0], int(heldout.labels[0]))
    fitted_knn.append(torch.from_numpy(heldout.obs[1:3]), torch.from_numpy(heldout.labels[1:3]))
    fitted_knn.append(heldout.obs[3:5], heldout.labels[3:5].astype(bool))
    assert fitted_knn.size == 128 + 5
    assert fitted_knn.values[-5:].tolist() == heldout.labels[:5].astype(float).tolist()


def test_appending_nothing_changes_nothing(fitted_knn, phobia_pair):
    before = fitted_knn.fear(phobia_pair[1].obs)
    fitted_knn.append(np.zeros((0, 7, 7, 3), dtype=np.uint8), np.zeros(0, dtype=np.int64))
    assert fitted_knn.size == 128
    assert np.array_equal(fitted_knn.fear(phobia_pair[1].obs), before)


def test_append_leaves_the_global_rng_alone_and_records_no_gradients(phobia_pair):
    seen = []

    class Recording(fir_memory.create("knn").__class__):
        def append_features(self, examples):
            seen.append(torch.is_grad_enabled())
            torch.rand(3)  # draws from the RNG, which append must fork
            super().append_features(examples)

    memory = Recording()
    torch.manual_seed(11)
    expected = torch.rand(2)
    torch.manual_seed(11)
    memory.append(phobia_pair[0].obs[:6], phobia_pair[0].labels[:6])
    assert torch.equal(torch.rand(2), expected)
    assert seen == [False]


# -- bookkeeping ---------------------------------------------------------------------------


def test_size_follows_fit_append_write_and_clear(phobia_pair):
    data, heldout = phobia_pair
    memory = fir_memory.create("knn")
    assert memory.size == 0 and not memory.fitted
    memory.fit(data, heldout=heldout)
    assert memory.size == len(data)
    memory.append(heldout.obs[:7], heldout.labels[:7])
    memory.append(heldout.obs[7:8], heldout.labels[7:8])
    assert memory.size == len(data) + 8 == len(memory.values)
    memory.write(heldout)
    assert memory.size == len(heldout)
    memory.clear()
    assert memory.size == 0 and memory.fitted


def test_append_into_a_memory_never_fitted_makes_it_usable(phobia_pair):
    data, heldout = phobia_pair
    memory = fir_memory.create("knn", focus_sigma=1.0)
    memory.append(data.obs, data.labels)
    assert memory.fitted and memory.size == len(data)
    assert memory.accuracy(heldout) >= 0.95


def test_append_builds_a_vector_memory_of_unknown_width():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(50, 4))
    labels = (obs[:, 0] > 0).astype(int)
    memory = fir_memory.create("knn", encoder="vector", k=1)
    memory.append(obs, labels)
    assert memory.encoder.feature_dim == 4 and memory.size == 50
    assert memory.accuracy(PhobiaDataset(obs, labels)) == 1.0
    with pytest.raises(ObservationError, match="width 4"):
        memory.append(np.zeros((2, 3)), np.zeros(2))


# -- clear ---------------------------------------------------------------------------------


def test_a_cleared_memory_fears_nothing_and_learns_from_appends_alone(fitted_knn, phobia_pair):
    data, heldout = phobia_pair
    parameters_before = fitted_knn.config
    fitted_knn.clear()
    assert fitted_knn.size == 0 and fitted_knn.fitted and fitted_knn.config == parameters_before
    fear = fitted_knn.fear(heldout.obs)
    assert fear.shape == (len(heldout),) and fear.dtype == np.float32 and not fear.any()
    assert fitted_knn.fear(heldout.obs[0]) == 0.0
    fitted_knn.append(data.obs, data.labels)
    assert fitted_knn.accuracy(heldout) >= 0.95


def test_a_fresh_vector_memory_can_be_cleared_before_it_knows_its_width():
    memory = fir_memory.create("knn", encoder="vector")
    memory.clear()
    assert memory.fitted and memory.size == 0
    assert not memory.fear(np.ones((3, 5))).any()
    memory.append(np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([1, 0]))
    assert memory.fear(np.array([1.0, 0.1])) > 0.5


def test_the_oracle_refuses_appends_and_keeps_scoring_after_clear(phobia_pair):
    heldout = phobia_pair[1]
    oracle = fir_memory.create("oracle")
    with pytest.raises(NotImplementedError, match="OracleMemory .* stores none"):
        oracle.append(heldout.obs[:2], heldout.labels[:2])
    oracle.clear()
    assert oracle.size == 0
    assert np.array_equal(oracle.fear(heldout.obs), heldout.labels.astype(np.float32))


def test_memories_that_need_no_examples_are_not_silenced(constant_memory):
    memory = constant_memory(0.25)
    assert memory.size == 0
    assert memory.fear(np.zeros((7, 7, 3), dtype=np.uint8)) == pytest.approx(0.25)


def test_a_backend_without_append_says_so(phobia_pair):
    class Stored(FearMemory[MemoryConfig]):
        def build(self, feature_dim):
            self.register_buffer("rows", torch.zeros(0, feature_dim))

        def write_features(self, examples):
            self.rows = examples.features

        def score(self, features):
            return torch.zeros(features.shape[0])

    memory = Stored()
    memory.write(phobia_pair[0])
    assert memory.size == 0  # no stored_count: no count, and no silencing
    with pytest.raises(NotImplementedError, match="Stored cannot append examples"):
        memory.append(phobia_pair[0].obs[:2], phobia_pair[0].labels[:2])
    memory.clear()  # the default clear writes no examples
    assert memory.rows.shape == (0, memory.encoder.feature_dim)


# -- checkpoints ---------------------------------------------------------------------------


@pytest.mark.parametrize("focus", [None, 1.0], ids=["bit-packed", "float32"])
def test_a_checkpoint_after_appends_holds_the_filled_rows_and_gives_identical_fear(
    tmp_path, phobia_pair, focus
):
    data, heldout = phobia_pair
    memory = fir_memory.create("knn", focus_sigma=focus)
    memory.fit(data, heldout=heldout)
    for start in range(0, 40, 3):
        memory.append(heldout.obs[start : start + 3], heldout.labels[start : start + 3])
    stored = memory.packed if focus is None else memory.keys
    grown = memory.__dict__["_growables"]["packed" if focus is None else "keys"]
    assert grown.capacity > len(grown) == len(data) + 42 == len(stored)
    path = tmp_path / "appended.safetensors"
    memory.save(path)
    with safe_open(path, framework="pt") as archive:
        shapes = {key: tuple(archive.get_slice(key).get_shape()) for key in archive.keys()}
    assert shapes["values"] == (len(data) + 42,)
    assert shapes["packed" if focus is None else "keys"][0] == len(data) + 42
    loaded = fir_memory.load(path)
    assert loaded.size == memory.size
    assert np.array_equal(loaded.fear(heldout.obs), memory.fear(heldout.obs))
    loaded.append(heldout.obs[42:50], heldout.labels[42:50])  # a loaded memory appends on
    memory.append(heldout.obs[42:50], heldout.labels[42:50])
    assert np.array_equal(loaded.fear(heldout.obs), memory.fear(heldout.obs))


def test_a_cleared_memory_survives_a_checkpoint(tmp_path, fitted_knn, phobia_pair):
    fitted_knn.clear()
    fitted_knn.save(tmp_path / "empty.safetensors")
    loaded = fir_memory.load(tmp_path / "empty.safetensors")
    assert loaded.fitted and loaded.size == 0
    assert not loaded.fear(phobia_pair[1].obs).any()


# -- the growable store ---------------------------------------------------------------------


def test_ten_thousand_single_appends_reallocate_a_logarithmic_number_of_times():
    store = Growable(torch.zeros(0, 3))
    for row in range(10_000):
        store.append(torch.full((1, 3), float(row)))
    assert len(store) == 10_000 and store.data.shape == (10_000, 3)
    assert torch.equal(store.data[:, 0], torch.arange(10_000, dtype=torch.float32))
    assert store.reallocations <= 11  # 16, 32, ..., 16384: log2(10,000 / 16) + 2
    assert store.capacity < 2 * 10_000 + 2


def test_growing_along_the_second_axis_keeps_a_strided_view():
    store = Growable(torch.arange(6.0).view(2, 3), dim=1)
    view = store.append(torch.tensor([[10.0], [20.0]]))
    assert torch.equal(view, torch.tensor([[0.0, 1, 2, 10], [3, 4, 5, 20]]))
    assert view.stride(1) == 1 and view.stride(0) == store.capacity
    with pytest.raises(ValueError, match="cannot append rows of shape"):
        store.append(torch.zeros(3, 1))


def test_appends_never_change_rows_handed_out_before():
    store = Growable(torch.zeros(0))
    first = store.append(torch.tensor([1.0, 2.0]))
    second = store.append(torch.tensor([3.0]))  # fits into the spare capacity: same storage
    assert second.data_ptr() == first.data_ptr()
    assert first.tolist() == [1.0, 2.0] and second.tolist() == [1.0, 2.0, 3.0]
    assert store.holds(second) and not store.holds(first)


def test_append_rows_adopts_a_buffer_that_was_replaced():
    module = torch.nn.Module()
    module.register_buffer("rows", torch.zeros(0, 2))
    append_rows(module, "rows", torch.ones(3, 2))
    module.rows = torch.full((1, 2), 7.0)  # replaced, e.g. by a write
    grown = append_rows(module, "rows", torch.ones(1, 2))
    assert "rows" in dict(module.named_buffers())
    assert torch.equal(grown, torch.tensor([[7.0, 7.0], [1.0, 1.0]]))
    assert torch.equal(module.state_dict()["rows"], grown)


def test_examples_reach_the_backend_as_encoded_features(fitted_knn, phobia_pair):
    received = []
    original = fitted_knn.append_features

    def spy(examples: Examples) -> None:
        received.append(examples)
        original(examples)

    fitted_knn.append_features = spy
    fitted_knn.append(phobia_pair[1].obs[:3], phobia_pair[1].labels[:3])
    (examples,) = received
    assert examples.features.shape == (3, 539) and examples.features.dtype == torch.float32
    assert (
        examples.labels.dtype == torch.int64
        and examples.labels.tolist() == phobia_pair[1].labels[:3].tolist()
    )
