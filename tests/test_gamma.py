"""The price of death and the agent's discount: check_gamma and agent_gamma."""

import warnings

import gymnasium as gym
import pytest
from gymnasium.vector import SyncVectorEnv
from minigrid.wrappers import ImgObsWrapper
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import fir_memory
from fir_memory.forms import DeathPriceWarning, GammaMismatchWarning, check_gamma
from fir_memory.forms.gamma import agent_gamma
from fir_memory.wrappers.env import FearReward
from fir_memory.wrappers.sb3 import FearReward as VecFearReward
from fir_memory.wrappers.vector import FearReward as GymVecFearReward


@pytest.fixture
def oracle():
    return fir_memory.create("oracle")


def lava_gap() -> gym.Env:
    return ImgObsWrapper(gym.make("MiniGrid-LavaGapS5-v0"))


def test_check_gamma_warns_when_an_sb3_model_discounts_otherwise_and_can_fix_it(oracle):
    venv = VecFearReward(make_vec_env(lava_gap, n_envs=2, seed=0), oracle, scale=0.01)  # gamma 0.99
    model = PPO("MlpPolicy", venv, gamma=0.9, n_steps=16, batch_size=32, device="cpu")
    assert agent_gamma(model) == 0.9
    with pytest.warns(
        GammaMismatchWarning, match=r"gamma=0.99 but the agent discounts by 0.9.*price of death"
    ):
        assert check_gamma(model) == [venv]
    assert check_gamma(model, fix=True) == [venv]
    assert venv.shaping.gamma == 0.9 and venv.shaping.price == pytest.approx(0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_gamma(model) == []


def test_an_explicit_death_price_or_the_penalty_mode_needs_no_gamma(oracle):
    envs = SyncVectorEnv([lambda: FearReward(lava_gap(), oracle, scale=0.01, death_price=0.2)])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_gamma(envs, 0.5) == []
        assert check_gamma(FearReward(lava_gap(), oracle, scale=0.01, mode="penalty"), 0.5) == []


def test_check_gamma_finds_per_env_and_gymnasium_vector_wrappers(oracle):
    per_env = SyncVectorEnv([lambda: FearReward(lava_gap(), oracle, scale=0.01)] * 2)
    with pytest.warns(GammaMismatchWarning):
        assert len(check_gamma(per_env, 0.95)) == 2
    batched = GymVecFearReward(SyncVectorEnv([lava_gap] * 2), oracle, scale=0.01, gamma=0.95)
    assert check_gamma(batched, 0.95) == []
    with pytest.raises(TypeError, match="discount"):
        agent_gamma("0.99")


def test_the_death_price_warning_names_the_declared_reward(oracle):
    with pytest.warns(DeathPriceWarning, match="exceeds the largest task reward 1"):
        FearReward(lava_gap(), oracle, scale=0.05, max_reward=1.0)  # 0.05 / 0.01 = 5 > 1
