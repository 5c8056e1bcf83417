import pickle

import numpy as np
import pytest

from fir_memory import DataError
from fir_memory.dataset import PhobiaDataset
from fir_memory.minigrid import codes
from fir_memory.minigrid.collection import collect, labelled


def test_collect_is_balanced_and_labelled_by_the_front_cell(phobia_pair):
    data, heldout = phobia_pair
    assert data.obs.shape == (128, 7, 7, 3) and data.obs.dtype == np.uint8
    assert data.counts == {"avoid": 64, "other": 64}
    assert heldout.counts == {"avoid": 256, "other": 256}
    front = data.obs[:, 3, 5, 0]
    assert np.array_equal(data.labels == 1, np.isin(front, [codes.LAVA, codes.BALL]))
    assert data.meta["source"] == "collect" and data.meta["seed"] == 0


def test_collect_places_both_hazards_and_only_the_asked_ones():
    both = collect(32, seed=1)
    fronts = set(both.obs[both.labels == 1, 3, 5, 0].tolist())
    assert fronts == {codes.LAVA, codes.BALL}
    lava_only = collect(16, hazards=("lava",), seed=1)
    assert set(lava_only.obs[..., 0].ravel().tolist()).isdisjoint({codes.BALL})


def test_collect_is_deterministic_for_a_seed_and_differs_across_seeds():
    first, again, other = collect(16, seed=7), collect(16, seed=7), collect(16, seed=8)
    assert np.array_equal(first.obs, again.obs) and np.array_equal(first.labels, again.labels)
    assert not np.array_equal(first.obs, other.obs)


@pytest.mark.parametrize(
    ("kwargs", "phrase"),
    [
        ({"shots_per_class": 0}, "shots_per_class"),
        ({"shots_per_class": 4, "hazards": ("fire",)}, "hazards"),
        ({"shots_per_class": 4, "sizes": (3,)}, "sizes"),
    ],
)
def test_collect_refuses_bad_arguments(kwargs, phrase):
    with pytest.raises(DataError, match=phrase):
        collect(**kwargs)


def test_split_is_stratified_seeded_and_disjoint(phobia_pair):
    data, _ = phobia_pair
    train, held = data.split(0.25, seed=3)
    assert held.counts == {"avoid": 16, "other": 16} and train.counts == {"avoid": 48, "other": 48}
    again_train, _ = data.split(0.25, seed=3)
    other_train, _ = data.split(0.25, seed=4)
    assert np.array_equal(train.obs, again_train.obs)
    assert not np.array_equal(train.obs, other_train.obs)
    rows = {row.tobytes() + bytes([label]) for row, label in zip(data.obs, data.labels, strict=True)}
    assert len(train) + len(held) == len(data)
    assert {r.tobytes() + bytes([lab]) for r, lab in zip(train.obs, train.labels, strict=True)} <= rows


def test_save_and_load_round_trip(tmp_path, small_phobia):
    path = tmp_path / "phobia.npz"
    small_phobia.save(path)
    loaded = PhobiaDataset.load(path)
    assert np.array_equal(loaded.obs, small_phobia.obs)
    assert np.array_equal(loaded.labels, small_phobia.labels)
    assert loaded.meta == small_phobia.meta


def test_load_refuses_pickles_and_missing_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="no phobia dataset"):
        PhobiaDataset.load(tmp_path / "missing.npz")
    path = tmp_path / "objects.npz"
    with open(path, "wb") as handle:
        np.savez(handle, obs=np.array([object()], dtype=object), labels=np.zeros(1), meta=np.array("{}"))
    with pytest.raises(DataError, match="not a readable phobia dataset"):
        PhobiaDataset.load(path)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(pickle.dumps({"obs": 1}))
    with pytest.raises(DataError):
        PhobiaDataset.load(garbage)


def test_dataset_validates_shapes_and_labels():
    with pytest.raises(DataError, match="labels must be 0"):
        PhobiaDataset(np.zeros((2, 7, 7, 3)), np.array([0, 2]))
    with pytest.raises(DataError, match="shape"):
        PhobiaDataset(np.zeros((3, 7, 7, 3)), np.array([0, 1]))


@pytest.mark.parametrize(
    "env_id",
    ["MiniGrid-LavaGapS7-v0", "MiniGrid-Dynamic-Obstacles-6x6-v0", "MiniGrid-DistShift1-v0"],
)
def test_labelled_gives_balanced_oracle_labels_of_any_environment(env_id):
    data = labelled(env_id, 40, seed=0)
    assert data.counts == {"avoid": 20, "other": 20}
    assert np.array_equal(data.labels, codes.oracle_labels(data.obs))
    assert np.array_equal(labelled(env_id, 40, seed=0).obs, data.obs)


def test_labelled_can_keep_the_walks_own_mix():
    data = labelled("MiniGrid-LavaCrossingS9N1-v0", 60, seed=0, balanced=False)
    assert len(data) == 60
    assert 0 < data.counts["avoid"] < 30
