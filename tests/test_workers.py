"""Worker processes: one torch and one BLAS thread each, and py.typed / typing for the package."""

import importlib.resources
import pickle
import typing
from functools import partial

import gymnasium as gym
import numpy as np
from gymnasium.vector import AsyncVectorEnv

from fir_memory.memory import FearMemory
from fir_memory.workers import single_threaded


class ThreadReport(gym.Wrapper):
    """Puts the torch and the BLAS thread counts of the process it runs in into every info."""

    def reset(self, **kwargs):
        import torch
        from threadpoolctl import threadpool_info

        obs, info = self.env.reset(**kwargs)
        info["threads"] = torch.get_num_threads()
        info["blas_threads"] = max(
            pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"
        )
        return obs, info


def make_cartpole() -> gym.Env:
    return ThreadReport(gym.make("CartPole-v1"))


def test_single_threaded_factories_pickle_and_set_one_thread_in_the_worker():
    factory = single_threaded(partial(make_cartpole))
    assert callable(pickle.loads(pickle.dumps(factory)))
    envs = AsyncVectorEnv([factory] * 2, context="spawn")
    try:
        _, info = envs.reset(seed=0)
        np.testing.assert_array_equal(info["threads"], [1, 1])
        np.testing.assert_array_equal(info["blas_threads"], [1, 1])
    finally:
        envs.close()


def test_the_package_is_typed_and_fear_has_overloads():
    assert (importlib.resources.files("fir_memory") / "py.typed").is_file()
    overloads = typing.get_overloads(FearMemory.fear)
    returns = [typing.get_type_hints(o)["return"] for o in overloads]
    assert returns[:2] == [np.ndarray, float]
