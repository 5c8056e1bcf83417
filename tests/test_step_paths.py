"""The per-step fast paths (issue 13's speed work) give what the general paths give, and refuse the same.

The MiniGrid encoder checks and encodes a uint8 batch by a short path, the vector
wrappers score a step where no episode ended by a short path; these tests hold
each against the general path or a per-env reference.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import SyncVectorEnv
from minigrid.wrappers import ImgObsWrapper
from stable_baselines3.common.vec_env import DummyVecEnv

import fir_memory
from fir_memory import ObservationError
from fir_memory.minigrid.encoder import MiniGridEncoder
from fir_memory.wrappers.env import FearReward
from fir_memory.wrappers.sb3 import FearReward as VecFearReward
from fir_memory.wrappers.vector import FearReward as GymVecFearReward
from fir_memory.wrappers.vector import FearShield as GymVecFearShield

ENCODERS = [
    {},
    {"focus_sigma": 1.5},
    {"channels": "all"},
    {"channels": "all", "focus_sigma": 2.0},
]


def views(count: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    batch = rng.integers(0, 11, size=(count, 7, 7, 3)).astype(np.uint8)
    batch[..., 1] %= 6
    batch[..., 2] %= 3
    return batch


@pytest.mark.parametrize("settings", ENCODERS, ids=["default", "focus", "all", "all-focus"])
@pytest.mark.parametrize("count", [1, 8, 300])
def test_the_small_batch_encoding_equals_the_large_batch_one(settings, count):
    # Batches above 1024 views are encoded in torch by a scatter; smaller ones in numpy.
    encoder = MiniGridEncoder(**settings)
    batch = views(count)
    large = np.concatenate([batch] * (1100 // count + 1))
    small_features = encoder.encode(encoder.batch(batch)[0])
    large_features = encoder.encode(encoder.batch(large)[0])
    assert small_features.dtype == torch.float32
    assert torch.equal(small_features, large_features[:count])


@pytest.mark.parametrize("settings", ENCODERS[:3], ids=["default", "focus", "all"])
def test_strided_and_single_views_take_the_general_path_to_the_same_features(settings):
    encoder = MiniGridEncoder(**settings)
    batch = views(6)
    expected = encoder.encode(encoder.batch(batch)[0])
    strided = np.repeat(batch, 2, axis=0)[::2]  # the same views, not contiguous
    assert torch.equal(encoder.encode(encoder.batch(strided)[0]), expected)
    assert torch.equal(encoder.encode(encoder.batch(batch.astype(np.int64))[0]), expected)
    assert torch.equal(encoder.encode(encoder.batch(batch[3])[0]), expected[3:4])
    assert encoder.batch(batch)[1] is False and encoder.batch(batch[3])[1] is True


@pytest.mark.parametrize("count", [1, 8, 300, 2000])
@pytest.mark.parametrize("where", [0, -1])
def test_a_bad_object_code_anywhere_in_a_uint8_batch_is_refused_with_the_values_found(count, where):
    batch = views(count)
    batch[where, 6, 6, 0] = 200
    for obs in (batch, batch.astype(np.int32)):  # the uint8 fast path and the general one
        with pytest.raises(
            ObservationError, match=r"object codes must lie in \[0, 10\], found values in \[0, 200\]"
        ):
            MiniGridEncoder().batch(obs)


def test_the_fast_path_checks_colour_and_state_codes_only_when_they_are_encoded():
    batch = views(8)
    batch[5, 2, 3, 1] = 9  # an impossible colour
    MiniGridEncoder().batch(batch)
    with pytest.raises(ObservationError, match=r"colour codes must lie in \[0, 5\]"):
        MiniGridEncoder(channels="all").batch(batch)
    batch = views(8)
    batch[5, 2, 3, 2] = 7  # an impossible state
    with pytest.raises(ObservationError, match=r"state codes must lie in \[0, 2\]"):
        MiniGridEncoder(channels="all").batch(batch)


def test_an_empty_uint8_batch_passes_and_scores_nothing():
    memory = fir_memory.create("oracle")
    assert memory.fear(np.zeros((0, 7, 7, 3), dtype=np.uint8)).shape == (0,)


def lava_gap() -> gym.Env:
    return ImgObsWrapper(gym.make("MiniGrid-LavaGapS5-v0", max_steps=9))


@pytest.fixture(scope="module")
def knn(phobia_pair):
    memory = fir_memory.create("knn")
    memory.fit(phobia_pair[0], heldout=phobia_pair[1])
    return memory


def test_the_sb3_vector_reward_equals_per_env_fear_rewards_over_endings_and_restarts(knn):
    # Episodes of at most 9 steps: many steps end an episode (lava, goal, time limit), many do not.
    settings = {"scale": 0.1, "tau": 0.2, "death_price": 0.5}
    batched = VecFearReward(DummyVecEnv([lava_gap] * 4), knn, **settings)
    apart = DummyVecEnv([lambda: FearReward(lava_gap(), knn, **settings)] * 4)
    batched.seed(3)
    apart.seed(3)
    batched.reset()
    apart.reset()
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(120):
        actions = rng.integers(0, 3, size=4)
        _, rewards, dones, infos = batched.step(actions)
        _, expected, expected_dones, expected_infos = apart.step(actions)
        np.testing.assert_array_equal(dones, expected_dones)
        assert rewards.dtype == np.float32
        np.testing.assert_allclose(rewards, expected, rtol=0, atol=1e-6)
        for info, reference in zip(infos, expected_infos, strict=True):
            for key in ("fear", "fear_before", "fear_reward", "intrinsic_reward"):
                assert info[key] == pytest.approx(reference[key], abs=1e-12), key
            assert isinstance(info["fear"], float) and isinstance(info["fear_reward"], float)
        ended += int(dones.sum())
    assert ended > 20


def test_the_gym_vector_infos_are_arrays_of_their_own(knn):
    envs = GymVecFearReward(GymVecFearShield(SyncVectorEnv([lava_gap] * 3), knn), scale=0.1)
    envs.reset(seed=0)
    _, _, _, _, info = envs.step(np.zeros(3, dtype=np.int64))
    keys = ["fear", "fear_before", "extrinsic_reward", "fear_reward", "intrinsic_reward", "shielded"]
    masks = [info["_" + key] for key in keys]
    assert all(mask.dtype == bool and mask.shape == (3,) and mask.all() for mask in masks)
    masks[0][0] = False  # a mask written to changes no other key's mask, nor the signal's fear
    assert all(mask[0] for mask in masks[1:])
    fear = envs.signal.fear.copy()
    info["fear"][:] = -1.0
    np.testing.assert_array_equal(envs.signal.fear, fear)
    assert info["fear"] is not envs.signal.fear_after and info["fear_before"] is not envs.signal.fear_before
