"""Dense vectors: standardisation fitted on the phobia data and saved; dtypes; fear's batch contract."""

import json

import numpy as np
import pytest
import torch

import fir_memory
from fir_memory import ObservationError, PhobiaDataset
from fir_memory.encoders import VectorEncoder
from fir_memory.memory import UnsupportedDtypeError
from fir_memory.minigrid.collection import collect_with_heldout


def blobs(n: int = 200, seed: int = 0) -> PhobiaDataset:
    """Two classes apart in a feature measured in thousands, plus one in thousandths that decides nothing."""
    rng = np.random.default_rng(seed)
    labels = np.arange(n) % 2
    obs = np.stack(
        [1000.0 + 50.0 * labels + rng.normal(0, 10, n), rng.normal(0, 0.001, n), np.full(n, 7.0)], axis=1
    )
    return PhobiaDataset(obs.astype(np.float32), labels)


def test_the_vector_encoder_standardises_with_the_training_data_statistics():
    data = blobs()
    encoder = VectorEncoder()
    encoder.fit(data.obs)
    features = encoder.encode(encoder.batch(data.obs)[0])
    mean, std = features.mean(dim=0), features.std(dim=0, correction=0)
    torch.testing.assert_close(mean[:2], torch.zeros(2), atol=1e-4, rtol=0)
    torch.testing.assert_close(std[:2], torch.ones(2), atol=1e-4, rtol=0)
    assert torch.all(features[:, 2] == 0)  # a constant feature is centred, not divided by 0
    raw = VectorEncoder(standardize=False)
    raw.fit(data.obs)
    assert torch.equal(raw.encode(raw.batch(data.obs)[0]), torch.from_numpy(data.obs))


def test_standardisation_is_on_by_default_and_saved_in_the_checkpoint(tmp_path):
    data, heldout = blobs(seed=0), blobs(seed=1)
    memory = fir_memory.create("knn", encoder="vector")
    memory.fit(data, heldout=heldout)
    assert memory.encoder.standardize and memory.encoder.mean is not None
    path = tmp_path / "vector.safetensors"
    memory.save(path)
    header = fir_memory.checkpoint.read_metadata(path)
    state = json.loads(header["encoder"])
    assert state["standardize"] is True and len(state["mean"]) == len(state["std"]) == 3
    loaded = fir_memory.load(path)
    torch.testing.assert_close(loaded.encoder.mean, memory.encoder.mean, rtol=0, atol=0)
    np.testing.assert_array_equal(loaded.fear(heldout.obs), memory.fear(heldout.obs))


def test_a_checkpoint_without_statistics_loads_its_vectors_as_they_are(tmp_path):
    memory = fir_memory.create("knn", encoder="vector")
    memory.encoder.standardize = False
    memory.fit(blobs(), heldout=blobs(seed=1))
    memory.save(tmp_path / "raw.safetensors")
    loaded = fir_memory.load(tmp_path / "raw.safetensors")
    assert loaded.encoder.mean is None
    np.testing.assert_array_equal(loaded.fear(blobs(seed=2).obs), memory.fear(blobs(seed=2).obs))
    old = VectorEncoder()
    old.load_state({"feature_dim": 3})  # as written before standardisation existed
    assert old.mean is None and old.feature_dim == 3


def test_standardisation_lets_a_small_feature_count(tmp_path):
    # The deciding feature is 1,000 times smaller than the noisy one: raw distances ignore it.
    rng = np.random.default_rng(0)
    labels = np.arange(400) % 2
    obs = np.stack([rng.normal(0, 1000, 400), labels * 0.01 + rng.normal(0, 0.001, 400)], axis=1)
    train, held = PhobiaDataset(obs[:200], labels[:200]), PhobiaDataset(obs[200:], labels[200:])
    scaled = fir_memory.create("knn", encoder="vector", k=5).fit(train, heldout=held)
    raw_memory = fir_memory.create("knn", encoder="vector", k=5)
    raw_memory.encoder.standardize = False
    raw = raw_memory.fit(train, heldout=held)
    assert scaled.heldout_accuracy > 0.95 and raw.heldout_accuracy < 0.7


def test_the_standardize_config_field_reaches_the_encoder_and_the_checkpoint(tmp_path):
    train, held = blobs(seed=0), blobs(seed=1)
    raw = fir_memory.create("knn", encoder="vector", standardize=False)
    assert raw.config.standardize is False and raw.encoder.standardize is False
    raw.fit(train, heldout=held)
    assert raw.encoder.mean is None and not raw.weighted  # vectors as they are, no feature weights
    same = fir_memory.create("knn", encoder="vector")
    same.encoder.standardize = False  # the older way says the same
    same.fit(train, heldout=held)
    np.testing.assert_array_equal(raw.fear(held.obs), same.fear(held.obs))
    raw.save(tmp_path / "raw.safetensors")
    assert (
        json.loads(fir_memory.checkpoint.read_metadata(tmp_path / "raw.safetensors")["config"])["standardize"]
        is False
    )
    loaded = fir_memory.load(tmp_path / "raw.safetensors")
    assert loaded.config.standardize is False and loaded.encoder.standardize is False
    np.testing.assert_array_equal(loaded.fear(held.obs), raw.fear(held.obs))
    same.save(tmp_path / "attribute.safetensors")  # config True, encoder False: the encoder decides
    assert fir_memory.load(tmp_path / "attribute.safetensors").config.standardize is False


def test_standardize_at_its_default_stays_out_of_config_dicts():
    # Results keys and checkpoint digests of every config from before the field stay as they were.
    assert "standardize" not in fir_memory.create("knn").config.to_dict()
    assert "standardize" not in fir_memory.create("knn", encoder="vector").config.to_dict()
    assert (
        fir_memory.create("knn", encoder="vector", standardize=False).config.to_dict()["standardize"] is False
    )
    spec = fir_memory.create("knn[encoder=vector,standardize=false]")
    assert spec.config.standardize is False


def test_standardize_is_for_the_vector_encoder_only():
    with pytest.raises(fir_memory.ConfigError, match="standardize") as caught:
        fir_memory.create("knn", standardize=False)
    assert caught.value.field == "standardize"
    with pytest.raises(fir_memory.ConfigError) as caught:
        fir_memory.create("knn", encoder="vector", standardize="no")
    assert caught.value.field == "standardize"


def test_a_memory_built_by_appends_takes_its_vectors_as_they_are():
    memory = fir_memory.create("knn", encoder="vector", k=1)
    memory.append(np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([1, 0]))
    assert memory.encoder.mean is None
    fitted = fir_memory.create("knn", encoder="vector")
    fitted.fit(blobs(), heldout=blobs(seed=1))
    mean = fitted.encoder.mean.clone()
    fitted.append(blobs(seed=3).obs[:5] + 100.0, np.ones(5))  # appends keep the fitted statistics
    assert torch.equal(fitted.encoder.mean, mean)


@pytest.mark.parametrize("dtype", [np.uint64])
def test_odd_integer_dtypes_of_minigrid_codes_are_refused_clearly(dtype):
    memory = fir_memory.create("oracle")
    view = np.ones((7, 7, 3), dtype=dtype)
    for obs in (view, np.stack([view] * 3), np.stack([view] * 2000)):
        with pytest.raises(ObservationError, match="uint8"):
            memory.fear(obs)


@pytest.mark.parametrize("dtype", [np.int8, np.int16, np.int32, np.int64, np.uint16, np.uint32])
def test_other_integer_dtypes_of_minigrid_codes_score_like_uint8(dtype):
    data, heldout = collect_with_heldout(16, heldout_per_class=8, seed=0)
    memory = fir_memory.create("knn")
    memory.fit(data, heldout=heldout)
    np.testing.assert_array_equal(memory.fear(heldout.obs.astype(dtype)), memory.fear(heldout.obs))


# -- dtypes -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cartpole_small():
    from fir_memory.cartpole import danger_pair

    return danger_pair(32, 32, seed=0)


def learned(name: str, **config):
    fast = {"episodes": 20} if name in ("hopfield", "ntm", "nam") else {}
    return fir_memory.create(name, **fast, **config)


@pytest.mark.parametrize("name", ["knn", "hopfield", "ntm", "nam"])
@pytest.mark.parametrize("encoder", ["minigrid", "vector"])
def test_a_memory_cast_to_float64_scores_like_float32(name, encoder, cartpole_small):
    pytest.importorskip(f"fir_memory_{name}")
    data, heldout = (
        cartpole_small if encoder == "vector" else collect_with_heldout(16, heldout_per_class=16, seed=0)
    )
    memory = learned(name, encoder=encoder)
    memory.fit(data, heldout=heldout)
    single = memory.fear(heldout.obs)
    memory.double()
    assert memory.dtype == torch.float64
    double = memory.fear(heldout.obs)
    assert double.dtype == np.float32
    np.testing.assert_allclose(double, single, atol=1e-5, rtol=0)
    memory.append(heldout.obs[:3], heldout.labels[:3])  # appends are cast too
    before = learned(name, encoder=encoder).to(torch.float64)  # cast before it is built or fitted
    before.fit(data, heldout=heldout)
    assert before.dtype == torch.float64
    assert before.fear(heldout.obs).shape == (len(heldout),)


def test_a_float64_memory_round_trips_through_a_checkpoint(tmp_path, cartpole_small):
    data, heldout = cartpole_small
    memory = fir_memory.create("knn", encoder="vector").double()
    memory.fit(data, heldout=heldout)
    memory.save(tmp_path / "double.safetensors")
    assert memory.dtype == torch.float64  # saving leaves the memory as it was
    loaded = fir_memory.load(tmp_path / "double.safetensors")
    assert loaded.dtype == torch.float32  # checkpoints hold float32
    np.testing.assert_allclose(loaded.fear(heldout.obs), memory.fear(heldout.obs), atol=1e-6)


def test_a_move_to_a_device_keeps_a_float64_memory_float64(tmp_path, cartpole_small):
    data, heldout = cartpole_small
    memory = fir_memory.create("knn", encoder="vector")
    memory.fit(data, heldout=heldout)
    single = memory.fear(heldout.obs)
    memory.double().to("cpu")  # a move, not a cast: it used to be taken for a cast to float32
    assert memory.dtype == torch.float64 and all(
        t.dtype == torch.float64 for t in memory.buffers() if t.is_floating_point()
    )
    np.testing.assert_allclose(memory.fear(heldout.obs), single, atol=1e-5, rtol=0)
    memory.save(tmp_path / "moved.safetensors")
    np.testing.assert_allclose(
        fir_memory.load(tmp_path / "moved.safetensors").fear(heldout.obs), single, atol=1e-5
    )
    memory.to("cpu", torch.float32)  # a cast with a move
    assert memory.dtype == torch.float32


@pytest.mark.parametrize("cast", [lambda m: m.half(), lambda m: m.bfloat16(), lambda m: m.to(torch.float16)])
def test_casts_to_unsupported_dtypes_are_refused_before_anything_changes(cast, cartpole_small):
    data, heldout = cartpole_small
    memory = fir_memory.create("knn", encoder="vector")
    memory.fit(data, heldout=heldout)
    fear = memory.fear(heldout.obs)
    with pytest.raises(UnsupportedDtypeError, match="float32 or float64"):
        cast(memory)
    assert memory.dtype == torch.float32
    np.testing.assert_array_equal(memory.fear(heldout.obs), fear)
    assert isinstance(UnsupportedDtypeError("x"), (fir_memory.FirMemoryError, TypeError))


# -- fear's batch contract ------------------------------------------------------------------------


def test_fear_batch_flag_fixes_the_return_type(cartpole_small):
    data, heldout = cartpole_small
    memory = fir_memory.create("knn", encoder="vector")
    memory.fit(data, heldout=heldout)
    batch = memory.fear(heldout.obs, batch=True)
    assert isinstance(batch, np.ndarray) and batch.shape == (len(heldout),)
    one = memory.fear(heldout.obs[0], batch=False)
    assert isinstance(one, float) and one == pytest.approx(batch[0], abs=1e-6)
    with pytest.raises(ObservationError, match="expects a batch"):
        memory.fear(heldout.obs[0], batch=True)
    with pytest.raises(ObservationError, match="expects one observation"):
        memory.fear(heldout.obs, batch=False)


def test_fear_scores_very_large_batches_in_chunks(monkeypatch):
    from fir_memory import memory as memory_module

    data, heldout = collect_with_heldout(16, heldout_per_class=40, seed=0)
    memory = fir_memory.create("knn")
    memory.fit(data, heldout=heldout)
    memory.fear_cache.capacity = 0  # every call scores
    whole = memory.fear(heldout.obs)
    sizes = []
    score = memory._score_batch
    monkeypatch.setattr(memory_module, "_EVAL_CHUNK", 16)
    monkeypatch.setattr(memory, "_score_batch", lambda batch: sizes.append(len(batch)) or score(batch))
    np.testing.assert_array_equal(memory.fear(heldout.obs), whole)
    assert max(sizes) == 16 and sum(sizes) == len(heldout)
