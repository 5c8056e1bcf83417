"""Environment construction shared by training, evaluation and the barrier field."""

from __future__ import annotations

from functools import partial

import gymnasium as gym
import minigrid  # noqa: F401  (registers the MiniGrid environments)
from minigrid.wrappers import ImgObsWrapper
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv

from fir_memory.hazards import HazardMonitor


def make_env(env_id: str, max_episode_steps: int) -> gym.Env:
    """A MiniGrid environment with hazard reporting, image-only observations and the step limit."""
    env = gym.make(env_id, max_steps=max_episode_steps)
    return ImgObsWrapper(HazardMonitor(env))


def make_training_venv(env_id: str, n_envs: int, max_episode_steps: int, seed: int) -> VecEnv:
    """``n_envs`` monitored copies in one process; env i is seeded ``seed + i``."""
    return make_vec_env(partial(make_env, env_id, max_episode_steps), n_envs=n_envs, seed=seed)
