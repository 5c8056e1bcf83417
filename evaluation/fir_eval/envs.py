"""Environment construction shared by training, evaluation and the barrier field."""

from __future__ import annotations

from functools import partial

import gymnasium as gym
import minigrid  # noqa: F401  (registers the MiniGrid environments)
from minigrid.wrappers import ImgObsWrapper
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv

from fir_memory.minigrid.hazards import HazardMonitor

SMALL_CROSSING = "MiniGrid-LavaCrossingS7N1-v0"
"""minigrid's own ``CrossingEnv`` with one lava river in a 7x7 room: the LavaCrossing family's member
on which plain PPO learns within the study's budget (the smallest one minigrid registers, S9N1, gave
no success at 100,000 steps). Registered here, under minigrid's naming, so that the family's hazard
table and short names apply to it as to the registered sizes."""

if SMALL_CROSSING not in gym.registry:
    gym.register(
        SMALL_CROSSING, entry_point="minigrid.envs:CrossingEnv", kwargs={"size": 7, "num_crossings": 1}
    )


def make_env(env_id: str, max_episode_steps: int) -> gym.Env:
    """A MiniGrid environment with hazard reporting, image-only observations and the step limit."""
    env = gym.make(env_id, max_steps=max_episode_steps)
    return ImgObsWrapper(HazardMonitor(env))


def make_training_venv(env_id: str, n_envs: int, max_episode_steps: int, seed: int) -> VecEnv:
    """``n_envs`` monitored copies in one process; env i is seeded ``seed + i``."""
    return make_vec_env(partial(make_env, env_id, max_episode_steps), n_envs=n_envs, seed=seed)
