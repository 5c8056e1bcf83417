"""The fear reward on scripted transitions with the oracle (and a constant memory)."""

import numpy as np
import pytest
from gymnasium.wrappers import FilterObservation
from minigrid.wrappers import ImgObsWrapper
from stable_baselines3.common.vec_env import DummyVecEnv

import fir_memory
from fir_memory import ConfigError, NotFittedError
from fir_memory.forms import FearShaping
from fir_memory.wrappers.env import FearReward
from fir_memory.wrappers.sb3 import FearReward as VecFearReward

from .conftest import LavaCorner

LEFT, RIGHT, FORWARD = 0, 1, 2
SCALE, GAMMA = 0.01, 0.99


@pytest.fixture
def oracle():
    return fir_memory.create("oracle")


@pytest.mark.parametrize("wrap_image", [False, True], ids=["dict-obs", "image-obs"])
def test_barrier_prices_dying_from_a_feared_state_and_nothing_else(oracle, wrap_image):
    env = LavaCorner()
    env = FearReward(ImgObsWrapper(env) if wrap_image else env, oracle, scale=SCALE, gamma=GAMMA)
    _, info = env.reset(seed=0)
    assert info["fear"] == 1.0
    _, reward, _, _, info = env.step(RIGHT)  # turning away from the lava costs nothing
    assert (reward, info["fear"], info["intrinsic_reward"]) == (0.0, 0.0, 0.0)
    _, reward, _, _, info = env.step(LEFT)  # facing the lava again: one step of fear
    assert reward == pytest.approx(-SCALE) and info["fear"] == 1.0
    _, reward, terminated, _, info = env.step(FORWARD)  # into the lava from a feared state
    assert terminated
    assert info["intrinsic_reward"] == pytest.approx(-SCALE / (1 - GAMMA))
    assert info["extrinsic_reward"] == 0.0 and reward == pytest.approx(-SCALE / (1 - GAMMA))


def test_a_goal_step_costs_nothing(oracle):
    env = FearReward(LavaCorner(), oracle, scale=SCALE, gamma=GAMMA)
    env.reset(seed=0)
    env.step(RIGHT)
    _, reward, terminated, _, info = env.step(FORWARD)
    assert terminated and info["intrinsic_reward"] == 0.0
    assert info["extrinsic_reward"] > 0 and reward == pytest.approx(info["extrinsic_reward"])


def test_penalty_mode_charges_only_the_state_reached(oracle):
    env = FearReward(LavaCorner(), oracle, scale=SCALE, mode="penalty")
    env.reset(seed=0)
    assert env.step(LEFT)[4]["intrinsic_reward"] == 0.0  # now facing the top wall
    assert env.step(RIGHT)[4]["intrinsic_reward"] == pytest.approx(-SCALE)  # facing the lava
    _, _, terminated, _, info = env.step(FORWARD)
    assert terminated and info["intrinsic_reward"] == 0.0  # dying ends the penalty: the flaw


def test_truncation_by_the_time_limit_is_not_priced_as_termination(oracle):
    env = FearReward(LavaCorner(max_steps=2), oracle, scale=SCALE, gamma=GAMMA)
    env.reset(seed=0)
    env.step(RIGHT)
    _, _, terminated, truncated, info = env.step(LEFT)
    assert truncated and not terminated
    assert info["intrinsic_reward"] == pytest.approx(-SCALE)


def test_tau_gates_weak_fear(constant_memory):
    for fear, expected in [(0.2, 0.0), (0.5, 0.0), (0.75, -SCALE * 0.5), (1.0, -SCALE)]:
        env = FearReward(LavaCorner(), constant_memory(fear), scale=SCALE, tau=0.5)
        env.reset(seed=0)
        assert env.step(RIGHT)[4]["intrinsic_reward"] == pytest.approx(expected)


def test_shaping_validates_its_settings():
    with pytest.raises(ConfigError, match="mode"):
        FearShaping(0.1, mode="fear")
    with pytest.raises(ConfigError, match="tau"):
        FearShaping(0.1, tau=1.0)
    with pytest.raises(ConfigError, match="gamma"):
        FearShaping(0.1, gamma=1.0)
    with pytest.raises(ConfigError, match="scale"):
        FearShaping(-1.0)


def test_an_unfitted_memory_is_refused_before_training():
    with pytest.raises(NotFittedError):
        FearReward(LavaCorner(), fir_memory.create("knn"), scale=SCALE)


def counted(memory):
    calls = []
    original = memory.fear

    def fear(obs):
        calls.append(np.asarray(obs).shape)
        return original(obs)

    memory.fear = fear
    return calls


@pytest.mark.parametrize("observation", ["image", "dict"])
def test_vector_wrapper_scores_terminal_observations_in_one_call_per_step(oracle, observation):
    def make():
        env = LavaCorner()
        return ImgObsWrapper(env) if observation == "image" else FilterObservation(env, ["image"])

    calls = counted(oracle)
    venv = VecFearReward(DummyVecEnv([make, make]), oracle, scale=SCALE, gamma=GAMMA)
    venv.reset()
    _, rewards, dones, infos = venv.step(np.array([FORWARD, RIGHT]))
    assert list(dones) == [True, False]
    assert rewards[0] == pytest.approx(-SCALE / (1 - GAMMA)) and rewards[1] == 0.0
    assert infos[0]["fear"] == 0.0  # the terminal observation: standing in lava, facing floor
    # Env 0 restarted facing the lava, so dying at once is priced from the new episode's fear.
    _, rewards, dones, infos = venv.step(np.array([FORWARD, FORWARD]))
    assert list(dones) == [True, True]
    assert rewards[0] == pytest.approx(-SCALE / (1 - GAMMA))
    assert infos[1]["intrinsic_reward"] == 0.0 and rewards[1] == pytest.approx(infos[1]["extrinsic_reward"])
    assert rewards[1] > 0
    assert [shape[0] for shape in calls] == [2, 3, 4]  # reset; 2 + 1 restarted; 2 + 2 restarted


def test_vector_wrapper_treats_time_limit_truncation_like_a_step(oracle):
    def make():
        return ImgObsWrapper(LavaCorner(max_steps=2))

    venv = VecFearReward(DummyVecEnv([make]), oracle, scale=SCALE, gamma=GAMMA)
    venv.reset()
    venv.step(np.array([RIGHT]))
    _, rewards, dones, infos = venv.step(np.array([LEFT]))
    assert dones[0] and infos[0]["TimeLimit.truncated"]
    assert rewards[0] == pytest.approx(-SCALE)
