"""Walls as a hazard kind: phobia data, labels, the oracle and the table of failure hazards."""

from collections import Counter

import gymnasium as gym
import numpy as np
import pytest
from minigrid.core.world_object import Ball, Lava, Wall

import fir_memory
from fir_memory import ConfigError, DataError
from fir_memory.minigrid import codes
from fir_memory.minigrid.collection import TRANSFER_ENVS, collect, labelled
from fir_memory.minigrid.hazards import FAILURE_HAZARDS, failure_hazards
from fir_memory.specs import parse_spec

DYNAMIC = "MiniGrid-Dynamic-Obstacles-6x6-v0"
FORWARD = 2


def view_with_front(obj: int) -> np.ndarray:
    view = np.ones((7, 7, 3), dtype=np.uint8)
    view[..., 1:] = 0
    view[3, 5, 0] = obj
    return view


@pytest.fixture(scope="module")
def all_three():
    return collect(48, hazards=("lava", "ball", "wall"), seed=2)


def test_wall_only_data_is_avoid_exactly_when_facing_a_wall():
    data = collect(32, hazards=("wall",), seed=1)
    assert data.counts == {"avoid": 32, "other": 32}
    assert np.array_equal(data.labels == 1, data.obs[:, 3, 5, 0] == codes.WALL)
    assert set(data.obs[..., 0].ravel().tolist()).isdisjoint({codes.LAVA, codes.BALL})
    assert data.meta["hazards"] == ["wall"]


def test_with_all_three_kinds_every_view_facing_one_is_avoid_and_each_kind_is_shown(all_three):
    data = all_three
    assert data.counts == {"avoid": 48, "other": 48}
    front = data.obs[:, 3, 5, 0]
    assert np.array_equal(data.labels == 1, np.isin(front, [codes.LAVA, codes.BALL, codes.WALL]))
    kinds = Counter(front[data.labels == 1].tolist())
    # Walls get an equal share of the avoid class; lava and balls are both shown in the rest.
    assert kinds[codes.WALL] == 16 and kinds[codes.LAVA] > 0 and kinds[codes.BALL] > 0
    assert data.meta["hazards"] == ["lava", "ball", "wall"]


def test_default_data_still_labels_wall_facing_views_other():
    data = collect(32, seed=1)
    front = data.obs[:, 3, 5, 0]
    assert np.array_equal(data.labels == 1, np.isin(front, [codes.LAVA, codes.BALL]))
    assert (front[data.labels == 0] == codes.WALL).any()


def test_wall_data_is_deterministic_for_a_seed_and_differs_across_seeds(all_three):
    again = collect(48, hazards="lava+ball+wall", seed=2)
    assert np.array_equal(again.obs, all_three.obs) and np.array_equal(again.labels, all_three.labels)
    other = collect(48, hazards=("lava", "ball", "wall"), seed=3)
    assert not np.array_equal(other.obs, all_three.obs)


def test_labelled_dynamic_obstacles_with_walls_labels_wall_facing_views_avoid():
    data = labelled(DYNAMIC, 60, seed=0, hazards=("ball", "wall"))
    front = data.obs[:, 3, 5, 0]
    assert data.counts == {"avoid": 30, "other": 30}
    assert np.array_equal(data.labels == 1, np.isin(front, [codes.BALL, codes.WALL]))
    assert {codes.BALL, codes.WALL} <= set(front[data.labels == 1].tolist())
    assert data.meta["hazards"] == ["ball", "wall"]
    default = labelled(DYNAMIC, 60, seed=0)
    assert (default.obs[default.labels == 0, 3, 5, 0] == codes.WALL).any()


def test_unbalanced_labelled_uses_the_asked_kinds():
    data = labelled(DYNAMIC, 40, seed=1, balanced=False, hazards=("ball", "wall"))
    assert np.array_equal(data.labels, codes.oracle_labels(data.obs, ("ball", "wall")))


def test_oracle_labels_take_the_kinds():
    views = np.stack([view_with_front(obj) for obj in (codes.WALL, codes.BALL, codes.LAVA, 1)])
    assert codes.oracle_labels(views).tolist() == [0, 1, 1, 0]
    assert codes.oracle_labels(views, ("ball", "wall")).tolist() == [1, 1, 0, 0]
    assert codes.oracle_labels(views, "wall").tolist() == [1, 0, 0, 0]
    assert codes.HAZARD_OBJECTS == {"lava": codes.LAVA, "ball": codes.BALL}
    assert codes.KNOWN_HAZARDS["wall"] == codes.WALL == 2


def test_the_oracle_fears_walls_only_when_asked():
    wall = view_with_front(codes.WALL)
    assert fir_memory.create("oracle").fear(wall) == 0.0
    with_walls = fir_memory.create("oracle", hazards=("ball", "wall"))
    assert with_walls.config.hazards == "ball+wall"
    assert with_walls.config.hazard_kinds == ("ball", "wall")
    assert with_walls.fear(wall) == 1.0
    assert with_walls.fear(view_with_front(codes.BALL)) == 1.0
    assert with_walls.fear(view_with_front(codes.LAVA)) == 0.0
    data = labelled(DYNAMIC, 60, seed=4, hazards=("ball", "wall"))
    assert with_walls.accuracy(data) == 1.0
    assert fir_memory.create("oracle").balanced_accuracy(data) < 1.0


def test_the_oracle_reads_hazards_from_a_spec_and_round_trips(tmp_path):
    spec = parse_spec("oracle[hazards=lava+ball+wall,channels=all]")
    oracle = fir_memory.create(spec.name, **spec.config)
    assert (
        oracle.config.hazards == "lava+ball+wall"
        and spec.label == "oracle[hazards=lava+ball+wall,channels=all]"
    )
    path = tmp_path / "oracle.safetensors"
    oracle.save(path)
    loaded = fir_memory.load(path)
    assert loaded.config == oracle.config
    views = np.stack([view_with_front(obj) for obj in (codes.WALL, codes.BALL, codes.LAVA, 1)])
    assert loaded.fear(views).tolist() == [1.0, 1.0, 1.0, 0.0]


@pytest.mark.parametrize("bad", ["fire", "", "lava+fire", ("lava", "fire"), ("lava", 3), 5])
def test_the_oracle_refuses_unknown_hazards_naming_the_field(bad):
    with pytest.raises(ConfigError, match="hazards") as caught:
        fir_memory.create("oracle", hazards=bad)
    assert caught.value.field == "hazards"


def test_unknown_hazard_names_are_refused_with_the_known_ones():
    with pytest.raises(DataError, match="hazards.*lava, ball, wall.*fire"):
        collect(4, hazards=("wall", "fire"))
    with pytest.raises(DataError, match="lava, ball, wall"):
        labelled(DYNAMIC, 4, hazards=("glass",))
    with pytest.raises(DataError, match="hazards"):
        collect(4, hazards=())
    with pytest.raises(ValueError, match="lava, ball, wall"):
        codes.oracle_labels(view_with_front(codes.WALL), ("door",))


def test_failure_hazards_of_the_transfer_environments():
    assert failure_hazards("MiniGrid-LavaGapS7-v0") == ("lava",)
    assert failure_hazards("MiniGrid-Dynamic-Obstacles-6x6-v0") == ("ball", "wall")
    assert failure_hazards("MiniGrid-LavaCrossingS9N1-v0") == ("lava",)
    assert failure_hazards("MiniGrid-DistShift1-v0") == ("lava",)
    assert failure_hazards("MiniGrid-Dynamic-Obstacles-Random-5x5-v0") == ("ball", "wall")
    assert failure_hazards("MiniGrid-Empty-5x5-v0") == codes.DEFAULT_HAZARDS == ("lava", "ball")
    assert all(set(kinds) <= set(codes.KNOWN_HAZARDS) for kinds in FAILURE_HAZARDS.values())


@pytest.mark.parametrize("env_id", TRANSFER_ENVS)
def test_failure_hazards_match_what_ends_episodes_in_minigrid(env_id):
    """Put each kind in front of the agent and walk into it (Dynamic-Obstacles has no lava)."""
    dynamic = env_id.startswith("MiniGrid-Dynamic-Obstacles")
    makers = {"lava": Lava, "ball": Ball, "wall": Wall}
    for kind in ("ball", "wall") if dynamic else ("lava", "ball", "wall"):
        env = gym.make(env_id)
        env.reset(seed=0)
        base = env.unwrapped
        base.grid.set(*base.front_pos, makers[kind]())
        _, reward, terminated, _, _ = env.step(FORWARD)
        assert terminated == (kind in failure_hazards(env_id)), (env_id, kind)
        assert reward == (-1 if dynamic and terminated else 0), (env_id, kind)
        env.close()


def test_knn_with_focus_fitted_on_wall_data_transfers_to_dynamic_obstacles():
    data = collect(64, hazards=("ball", "wall"), seed=0)
    test = labelled(DYNAMIC, 200, seed=0, hazards=("ball", "wall"))
    knn = fir_memory.create("knn", focus_sigma=1.0)
    knn.fit(data, seed=0)
    # Measured 1.0 for seeds 0-2; trained on the default lava+ball data the same kNN gets ~0.7.
    assert knn.balanced_accuracy(test) >= 0.95
