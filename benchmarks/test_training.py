"""Training overhead: PPO steps per second with the fear reward against plain PPO, side by side.

PPO runs with a learning rate of 0, so that both runs see exactly the same
trajectories (the policy never changes) and the only difference between them is
the cost of the fear reward, not what a differently rewarded agent happens to do.
Every other part of PPO (rollouts, advantage estimates, four epochs of gradients)
runs as usual. A run with fear and a plain one advance in lock-step, one PPO
update of one and then one of the other, so that a slow spell of the machine
slows both alike; the figure is the median over rounds of the two runs'
steps-per-second ratio (see ``conftest.training_overhead``).

The share of the training time spent in the fear wrappers is timed inside each
run too, by two clocks, one above the fear stack and one below it; the plain run
has the same two clocks with nothing between them, so that the clocks cost both
runs alike. On this fixed workload, 1 minus that share is what the ratio would
be on a quiet machine. The fear call costs several times more here than in a
loop of fear calls alone: between two calls the policy and the environments run,
and the memory's numpy and torch calls start from cold caches every step.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

import fir_memory
from fir_eval.envs import make_training_venv
from fir_eval.policy import MinigridFeaturesExtractor
from fir_memory.registry import backend_names
from fir_memory.wrappers.sb3 import FearReward as VecFearReward

from .conftest import record, training_overhead

SEGMENTS = 32
"""PPO updates of 1,024 steps per run: 32,768 steps, the length of the README's PPO example and about
that of the study's shortest runs (20,000-30,000 steps), so that the share of views new to the fear
cache is a training run's rather than a start's (8,192-step runs find 95% of their views in the
cache, these 98%)."""
ROUNDS = 5
ENV = "MiniGrid-LavaGapS7-v0"
TARGET = 0.95
"""Issue 13: at least 0.95 of plain PPO's steps per second, for every backend."""


class Clock(VecEnvWrapper):
    """Adds up the seconds spent in the vector env it wraps (``step_wait``, where DummyVecEnv steps)."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.seconds = 0.0

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        start = time.perf_counter()
        result = self.venv.step_wait()
        self.seconds += time.perf_counter() - start
        return result


def trainer(memory) -> Iterator[tuple[int, float]]:
    """PPO one update at a time: the steps so far and the seconds so far between the fear wrappers' clocks."""
    inner = Clock(make_training_venv(ENV, 8, 400, seed=0))
    venv = inner if memory is None else VecFearReward(inner, memory, scale=0.01)
    outer = Clock(venv)
    model = PPO(
        "CnnPolicy",
        outer,
        n_steps=128,
        batch_size=256,
        n_epochs=4,
        learning_rate=0.0,
        policy_kwargs={"features_extractor_class": MinigridFeaturesExtractor, "normalize_images": False},
        seed=0,
        device="cpu",
    )
    update = model.n_steps * model.n_envs
    model.learn(update)
    while True:
        yield model.num_timesteps, outer.seconds - inner.seconds
        model.learn(update, reset_num_timesteps=False)


@pytest.mark.parametrize("cache", ["cache", "no cache"])
@pytest.mark.parametrize("name", backend_names())
def test_training_overhead(name, cache, phobia_pair):
    memory = fir_memory.create(name)
    memory.fit(phobia_pair[0], heldout=phobia_pair[1])
    ratio, note = training_overhead(trainer, memory, ROUNDS, 8, segments=SEGMENTS, cache=cache == "cache")
    if cache == "cache":  # the library's default: the target
        record("training: PPO steps/s with VecFearReward / plain PPO (8 envs)", name, ratio,
               f">= {TARGET:g}", ratio >= TARGET, note)  # fmt: skip
    else:
        record("training, fear cache off: PPO steps/s with VecFearReward / plain PPO", name, ratio,
               "", None, note)  # fmt: skip
