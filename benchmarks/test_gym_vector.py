"""gymnasium's vector API: env steps per second with the batched fear reward against per-env wrapping.

A rollout loop over a ``SyncVectorEnv`` of 8 MiniGrid envs (LavaGapS7, 400-step
episodes, image observations), actions from a small torch policy as an agent
would draw them, runs in alternation: plain, with one ``FearReward`` around each
sub-environment (8 memory calls of one view per vector step), and with
``GymVecFearReward`` around the vector env (one call of 8 views). The figures
are each wrapped run's steps per second over the plain run's (the median over
rounds, paired round by round as in ``test_training``), and the batched wrapper's
over the per-env one's. The loop only acts (no learning), so the fear call is a far
larger share of its time than of a training run's; no target is set.
"""

from __future__ import annotations

import statistics
import time

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import SyncVectorEnv
from minigrid.wrappers import ImgObsWrapper

import fir_memory
from fir_memory.gym_vector import GymVecFearReward
from fir_memory.registry import backend_names
from fir_memory.reward import FearReward

from .conftest import record

ENV = "MiniGrid-LavaGapS7-v0"
ENVS = 8
STEPS = 4000
ROUNDS = 5


def make_env() -> gym.Env:
    return ImgObsWrapper(gym.make(ENV, max_steps=400))


def rollout(envs: gym.vector.VectorEnv, policy: torch.nn.Module) -> float:
    """Env steps per second of ``STEPS`` vector steps' worth of acting in ``envs``."""
    obs, _ = envs.reset(seed=0)
    start = time.perf_counter()
    for _ in range(STEPS // ENVS):
        with torch.no_grad():
            logits = policy(torch.as_tensor(obs, dtype=torch.float32).flatten(1))
        actions = torch.distributions.Categorical(logits=logits).sample().numpy()
        obs, _, _, _, _ = envs.step(actions)
    return STEPS / (time.perf_counter() - start)


@pytest.mark.parametrize("name", backend_names())
def test_gym_vector_fear_reward_throughput(name, phobia_pair):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        memory = fir_memory.create(name)
        if memory.requires_fit:
            memory.fit(phobia_pair[0], heldout=phobia_pair[1])
        policy = torch.nn.Sequential(torch.nn.Linear(147, 64), torch.nn.Tanh(), torch.nn.Linear(64, 3))
        builds = {
            "plain": lambda: SyncVectorEnv([make_env] * ENVS),
            "per-env": lambda: SyncVectorEnv([lambda: FearReward(make_env(), memory, scale=0.01)] * ENVS),
            "batched": lambda: GymVecFearReward(SyncVectorEnv([make_env] * ENVS), memory, scale=0.01),
        }
        speeds: dict[str, list[float]] = {key: [] for key in builds}
        rollout(builds["plain"](), policy)  # warm-up
        for _ in range(ROUNDS):
            for key, build in builds.items():
                speeds[key].append(rollout(build(), policy))
    finally:
        torch.set_num_threads(threads)
    plain = speeds["plain"]
    batched = statistics.median(b / p for b, p in zip(speeds["batched"], plain, strict=True))
    per_env = statistics.median(e / p for e, p in zip(speeds["per-env"], plain, strict=True))
    medians = {key: statistics.median(values) for key, values in speeds.items()}
    note = (
        f"median {medians['batched']:.0f} batched, {medians['per-env']:.0f} per-env, "
        f"{medians['plain']:.0f} plain env-steps/s; per-env / plain {per_env:.3f}"
    )
    section = "gymnasium vector, acting only: env steps/s with GymVecFearReward / plain SyncVectorEnv"
    record(section, name, batched, "", None, note)
    record("gymnasium vector: GymVecFearReward / per-env FearReward (env steps/s)", name, batched / per_env)
    assert np.isfinite(batched)
