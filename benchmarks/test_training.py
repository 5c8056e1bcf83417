"""Training overhead: PPO steps per second with the fear reward against plain PPO, side by side."""

from __future__ import annotations

import statistics
import time

import pytest
import torch
from stable_baselines3 import PPO

import fir_memory
from fir_eval.envs import make_training_venv
from fir_eval.policy import MinigridFeaturesExtractor
from fir_memory.registry import backend_names
from fir_memory.reward import VecFearReward

from .conftest import record

STEPS = 4096
ROUNDS = 3
ENV = "MiniGrid-LavaGapS7-v0"
TARGETS = {"ntm": 0.90}
DEFAULT_TARGET = 0.95


def steps_per_second(memory) -> float:
    venv = make_training_venv(ENV, 8, 400, seed=0)
    if memory is not None:
        venv = VecFearReward(venv, memory, scale=0.01)
    model = PPO(
        "CnnPolicy",
        venv,
        n_steps=128,
        batch_size=256,
        n_epochs=4,
        learning_rate=1e-3,
        policy_kwargs={"features_extractor_class": MinigridFeaturesExtractor, "normalize_images": False},
        seed=0,
        device="cpu",
    )
    start = time.perf_counter()
    model.learn(STEPS)
    return model.num_timesteps / (time.perf_counter() - start)


@pytest.mark.parametrize("name", backend_names())
def test_training_overhead(name, phobia_pair):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the harness runs each cell
    try:
        memory = fir_memory.create(name)
        memory.fit(phobia_pair[0], heldout=phobia_pair[1])
        steps_per_second(None)  # warm-up
        with_fear, plain = [], []
        for _ in range(ROUNDS):
            with_fear.append(steps_per_second(memory))
            plain.append(steps_per_second(None))
    finally:
        torch.set_num_threads(threads)
    ratio = statistics.median(with_fear) / statistics.median(plain)
    target = TARGETS.get(name, DEFAULT_TARGET)
    record(
        "training: PPO steps/s with VecFearReward / plain PPO (8 envs)",
        name,
        ratio,
        f">= {target:g}",
        ratio >= target,
        f"{statistics.median(with_fear):.0f} vs {statistics.median(plain):.0f} steps/s",
    )
