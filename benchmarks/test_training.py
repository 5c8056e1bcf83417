"""Training overhead: PPO steps per second with the fear reward against plain PPO, side by side.

PPO runs with a learning rate of 0, so that both runs see exactly the same
trajectories (the policy never changes) and the only difference between them is
the cost of the fear reward, not what a differently rewarded agent happens to do.
Every other part of PPO (rollouts, advantage estimates, four epochs of gradients)
runs as usual. Runs alternate, a run with fear and one without making a pair,
and the figure is the median over pairs of each pair's ratio, so that a slow
spell of the machine slows both runs of a pair alike. The share of the training
time spent in the fear wrapper itself is timed inside each run too: on this
fixed workload, 1 minus that share is what the ratio would be on a quiet machine.
"""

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

STEPS = 8192
ROUNDS = 7
ENV = "MiniGrid-LavaGapS7-v0"
TARGETS = {"ntm": 0.90}
DEFAULT_TARGET = 0.95


class TimedFearReward(VecFearReward):
    """VecFearReward that keeps the seconds spent in the fear stack: itself and the signal below it.

    The env under the signal is what is excluded (timed apart and subtracted): the
    signal's memory call is the fear wrapper's work too.
    """

    seconds = 0.0

    def step_wait(self):
        start = time.perf_counter()
        below = self.signal.venv  # the env the fear stack wraps
        inner = below.step_wait
        inner_seconds = 0.0

        def timed():
            nonlocal inner_seconds
            began = time.perf_counter()
            result = inner()
            inner_seconds += time.perf_counter() - began
            return result

        below.step_wait = timed
        try:
            return super().step_wait()
        finally:
            del below.step_wait
            self.seconds += time.perf_counter() - start - inner_seconds


def run(memory) -> tuple[float, float]:
    """Steps per second of one PPO run, and the share of its time spent in the fear wrapper."""
    venv = make_training_venv(ENV, 8, 400, seed=0)
    if memory is not None:
        venv = TimedFearReward(venv, memory, scale=0.01)
    model = PPO(
        "CnnPolicy",
        venv,
        n_steps=128,
        batch_size=256,
        n_epochs=4,
        learning_rate=0.0,
        policy_kwargs={"features_extractor_class": MinigridFeaturesExtractor, "normalize_images": False},
        seed=0,
        device="cpu",
    )
    start = time.perf_counter()
    model.learn(STEPS)
    seconds = time.perf_counter() - start
    share = venv.seconds / seconds if memory is not None else 0.0
    return model.num_timesteps / seconds, share


@pytest.mark.parametrize("name", backend_names())
def test_training_overhead(name, phobia_pair):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the harness runs each cell
    try:
        memory = fir_memory.create(name)
        memory.fit(phobia_pair[0], heldout=phobia_pair[1])
        run(None)  # warm-up
        with_fear, plain, shares = [], [], []
        for _ in range(ROUNDS):
            speed, share = run(memory)
            with_fear.append(speed)
            shares.append(share)
            plain.append(run(None)[0])
    finally:
        torch.set_num_threads(threads)
    ratio = statistics.median(f / p for f, p in zip(with_fear, plain, strict=True))
    share = statistics.median(shares)
    target = TARGETS.get(name, DEFAULT_TARGET)
    note = (
        f"median {statistics.median(with_fear):.0f} vs {statistics.median(plain):.0f} steps/s; "
        f"{share:.1%} of the time in the fear wrapper (1 - share = {1 - share:.3f})"
    )
    record("training: PPO steps/s with VecFearReward / plain PPO (8 envs)", name, ratio, f">= {target:g}",
           ratio >= target, note)  # fmt: skip
