"""The fear wrappers inside stable-baselines3 training, on- and off-policy."""

import gymnasium as gym
import numpy as np
from minigrid.wrappers import ImgObsWrapper
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

import fir_memory
from fir_memory.wrappers.env import FearReward
from fir_memory.wrappers.sb3 import FearReward as VecFearReward


class RecordRewards(BaseCallback):
    """Checks, on every step, that the reward SB3 sees is extrinsic plus intrinsic."""

    def __init__(self) -> None:
        super().__init__()
        self.steps = 0
        self.fear_seen = 0.0

    def _on_step(self) -> bool:
        rewards = np.asarray(self.locals["rewards"], dtype=np.float64)
        infos = self.locals["infos"]
        expected = [info["extrinsic_reward"] + info["intrinsic_reward"] for info in infos]
        np.testing.assert_allclose(rewards, expected, rtol=1e-5, atol=1e-6)
        self.fear_seen += sum(info["fear"] for info in infos)
        self.steps += 1
        return True


def test_ppo_trains_on_the_fear_reward_of_a_vector_env():
    oracle = fir_memory.create("oracle")
    venv = make_vec_env("MiniGrid-LavaGapS7-v0", n_envs=2, seed=0, wrapper_class=ImgObsWrapper)
    venv = VecFearReward(venv, oracle, scale=0.01)
    callback = RecordRewards()
    PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0).learn(128, callback=callback)
    assert callback.steps == 64
    assert callback.fear_seen > 0  # a random walk in LavaGap faces lava now and then


def test_dqn_trains_on_the_fear_reward_of_a_single_env():
    oracle = fir_memory.create("oracle")
    env = FearReward(ImgObsWrapper(gym.make("MiniGrid-LavaGapS7-v0")), oracle, scale=0.01)
    callback = RecordRewards()
    DQN("MlpPolicy", env, learning_starts=32, buffer_size=500, seed=0).learn(200, callback=callback)
    assert callback.steps == 200
