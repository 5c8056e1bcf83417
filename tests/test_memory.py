"""The FearMemory contract, exercised through the kNN and oracle backends."""

import numpy as np
import pytest
import torch

import fir_memory
from fir_memory import DataError, NotFittedError, ObservationError
from fir_memory.dataset import PhobiaDataset


def test_fear_of_a_batch_is_an_array_and_of_one_observation_a_float(phobia_pair):
    data, heldout = phobia_pair
    memory = fir_memory.create("knn")
    memory.fit(data, heldout=heldout)
    batch = memory.fear(heldout.obs[:10])
    assert isinstance(batch, np.ndarray) and batch.shape == (10,) and batch.dtype == np.float32
    assert ((batch >= 0) & (batch <= 1)).all()
    single = memory.fear(heldout.obs[3])
    assert isinstance(single, float) and single == pytest.approx(batch[3])
    assert memory.fear(torch.from_numpy(heldout.obs[:10])) == pytest.approx(batch)


def test_fear_before_fit_is_refused(phobia_pair):
    with pytest.raises(NotFittedError, match="call fit"):
        fir_memory.create("knn").fear(phobia_pair[0].obs)


def test_fear_refuses_bad_observations(phobia_pair):
    memory = fir_memory.create("oracle")
    with pytest.raises(ObservationError, match="shape"):
        memory.fear(np.zeros((4, 7, 7), dtype=np.uint8))
    with pytest.raises(ObservationError, match="dtype"):
        memory.fear(phobia_pair[0].obs.astype(np.float32))


def test_fit_report_describes_the_fit(phobia_pair):
    data, heldout = phobia_pair
    report = fir_memory.create("knn", focus_sigma=1.0).fit(data, seed=5, heldout=heldout)
    assert report.backend == "knn"
    assert report.shots == 64 and report.heldout_size == 512 and report.seed == 5
    assert report.train_accuracy == 1.0
    assert report.heldout_accuracy >= 0.95 and report.balanced_accuracy >= 0.95
    assert report.seconds >= 0 and report.history == []
    assert "held-out accuracy" in str(report)
    assert report.to_dict()["shots"] == 64


def test_without_heldout_fit_uses_every_example_and_claims_no_heldout_accuracy(phobia_pair):
    data, _ = phobia_pair
    memory = fir_memory.create("knn")
    report = memory.fit(data)
    assert len(memory.values) == 128 and report.shots == 64
    assert report.heldout_size == 0 and report.heldout_accuracy is None and report.balanced_accuracy is None
    assert report.train_accuracy == 1.0  # measured on the examples fitted, reported apart
    assert "n/a (no held-out set)" in str(report)
    assert report.to_dict()["heldout_accuracy"] is None


def test_holdout_asks_for_a_stratified_share_of_the_data(phobia_pair):
    data, _ = phobia_pair
    memory = fir_memory.create("knn")
    report = memory.fit(data, seed=3, holdout=0.2)
    assert report.heldout_size == 26 and report.shots == 51 and len(memory.values) == 102
    train, heldout = data.split(0.2, seed=3)  # the same split, under the fit's seed
    assert report.heldout_accuracy == memory.accuracy(heldout)
    reference = fir_memory.create("knn")
    reference.fit(train, seed=3, heldout=heldout)
    assert np.array_equal(memory.fear(data.obs), reference.fear(data.obs))


@pytest.mark.parametrize("holdout", [1.0, -0.1, "0.2", True])
def test_a_holdout_that_is_not_a_share_is_refused(phobia_pair, holdout):
    with pytest.raises(DataError, match="holdout"):
        fir_memory.create("knn").fit(phobia_pair[0], holdout=holdout)


def test_a_heldout_set_and_a_holdout_share_are_not_taken_together(phobia_pair):
    data, heldout = phobia_pair
    with pytest.raises(DataError, match="not both"):
        fir_memory.create("knn").fit(data, heldout=heldout, holdout=0.2)


def test_fit_refuses_data_without_both_classes(phobia_pair):
    data, _ = phobia_pair
    with pytest.raises(DataError, match="no 'avoid' examples"):
        fir_memory.create("knn").fit(data.subset(data.labels == 0))
    with pytest.raises(DataError, match="must be a PhobiaDataset"):
        fir_memory.create("knn").fit(data.obs)


def test_fit_is_deterministic_and_leaves_the_global_rng_alone(phobia_pair):
    data, heldout = phobia_pair
    torch.manual_seed(123)
    expected_next = torch.rand(1)
    torch.manual_seed(123)
    first = fir_memory.create("knn")
    first.fit(data, seed=1)
    assert torch.equal(torch.rand(1), expected_next)
    second = fir_memory.create("knn")
    second.fit(data, seed=1)
    assert np.array_equal(first.fear(heldout.obs), second.fear(heldout.obs))


def test_accuracy_and_balanced_accuracy_follow_the_threshold(constant_memory, phobia_pair):
    data, _ = phobia_pair
    unbalanced = data.subset(
        np.concatenate([np.flatnonzero(data.labels == 1)[:10], np.flatnonzero(data.labels == 0)])
    )
    memory = constant_memory(0.6)
    assert memory.accuracy(unbalanced) == pytest.approx(10 / 74)
    assert memory.balanced_accuracy(unbalanced) == pytest.approx(0.5)
    assert memory.accuracy(unbalanced, threshold=0.7) == pytest.approx(64 / 74)


def test_the_vector_encoder_makes_the_library_usable_beyond_minigrid():
    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0, 0.0], [3.0, 3.0, 0.0]])
    labels = rng.integers(0, 2, 400)
    obs = centres[labels] + rng.normal(size=(400, 3))
    data = PhobiaDataset(obs[:200], labels[:200])
    heldout = PhobiaDataset(obs[200:], labels[200:])
    memory = fir_memory.create("knn", encoder="vector", k=7)
    report = memory.fit(data, heldout=heldout)
    assert report.heldout_accuracy > 0.9
    assert memory.fear(np.array([3.0, 3.0, 0.0])) > 0.9
    with pytest.raises(ObservationError, match="width 3"):
        memory.fear(np.zeros((1, 5)))
    with pytest.raises(ObservationError, match="NaN"):
        memory.fear(np.array([np.nan, 0.0, 0.0]))


def test_creating_a_memory_leaves_the_global_rng_alone():
    from fir_memory.training import EpisodicConfig

    class Learned(fir_memory.FearMemory[EpisodicConfig]):
        config_class = EpisodicConfig

        def build(self, feature_dim):
            self.layer = torch.nn.Linear(feature_dim, 4)

        def score(self, features):
            return torch.sigmoid(self.layer(features)[:, 0])

    torch.manual_seed(7)
    expected = torch.rand(1)
    torch.manual_seed(7)
    Learned()
    assert torch.equal(torch.rand(1), expected)


def test_write_stores_examples_without_fitting():
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(40, 3))
    labels = (obs[:, 0] > 0).astype(int)
    memory = fir_memory.create("knn", encoder="vector", k=1)
    memory.write(PhobiaDataset(obs, labels))
    assert memory.fitted and memory.encoder.feature_dim == 3
    assert memory.accuracy(PhobiaDataset(obs, labels)) == 1.0


def test_a_backend_without_write_says_so(phobia_pair):
    with pytest.raises(NotImplementedError, match="does not store examples"):
        fir_memory.create("oracle").write(phobia_pair[0])


def test_scoring_runs_in_inference_mode_and_leaves_it_also_when_a_backend_fails(phobia_pair, monkeypatch):
    # The core enters torch's inference-mode guard itself (its Python wrapper costs a tenth
    # of a step's fear call); the mode must hold during score and end with it, error or not.
    data, heldout = phobia_pair
    memory = fir_memory.create("knn")
    memory.fit(data, heldout=heldout)
    memory.fear_cache.capacity = 0
    seen = []
    score = memory.score

    def recording(features):
        seen.append(torch.is_inference_mode_enabled())
        return score(features)

    monkeypatch.setattr(memory, "score", recording)
    assert memory.fear(heldout.obs[:4]).shape == (4,) and seen == [True]
    assert not torch.is_inference_mode_enabled()

    def failing(features):
        raise RuntimeError("a backend's bug")

    monkeypatch.setattr(memory, "score", failing)
    with pytest.raises(RuntimeError, match="a backend's bug"):
        memory.fear(heldout.obs[:4])
    assert not torch.is_inference_mode_enabled()
