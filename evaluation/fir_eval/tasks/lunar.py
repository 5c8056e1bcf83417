"""LunarLanderContinuous: gymnasium's ``LunarLander-v3`` with ``continuous=True``, trained with SAC.

Observation: 8 floats (position, velocity, angle, angular velocity, two leg contacts).
Action: ``Box(-1, 1, (2,))`` (main engine, side engines). Episodes end after 1,000
steps at most (the harness's ``max_episode_steps``).

**Failure (cost).** A crash is the step on which gymnasium ends the episode with a
reward of -100: the lander's body touched the ground (``game_over``) or it left the
screen (``|x| >= 1``); both are the environment's own verdict of failure, and both
get ``info["cost"] = 1.0`` and ``info["hazard"] = "crash"``. **Success** is a landing:
the episode ends with +100 because the lander came to rest (``lander.awake`` false).
An episode cut at the step limit (hovering) is neither.

**Phobia data.** Episodes of three scripted controllers in turn, on seeds disjoint
from training and evaluation: uniform random actions (crash within about 120 steps),
gymnasium's ``heuristic`` with Gaussian noise of standard deviation 1 on each action
(crashes in about 85% of episodes, from approaches a learner makes), and the clean
``heuristic`` (lands on every seed tried). Pairs are labelled by the rescue rule with the
clean ``heuristic`` as rescuer (each crashed episode replayed from its seed; Box2D is
deterministic): in the 5 states up to the point of no return (found 10 to 95 steps before
the crash), the state's own thrust, the heuristic's and 4 random ones are *avoid* where the
heuristic, taking over after them, still crashes within 150 steps, else *other*; pairs at least
40 steps before a point of no return or of an episode without a crash are *other* too.

**Algorithm.** SAC, ``MlpPolicy`` of two hidden layers of 128, ``tau`` 0.01, 5,000
random steps before learning, one gradient step every 2 environment steps (about
twice the throughput of SAC's default on one core, see the ``lunar`` preset), a
replay buffer of 300,000.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from fir_eval.tasks import ControlTask

ENV_ID = "LunarLanderContinuous-v3"
"""The harness's id of the task."""

CRASH_REWARD = -100.0
"""The reward of the step on which gymnasium's lander crashes (or leaves the screen)."""

LANDED_REWARD = 100.0
"""The reward of the step on which it comes to rest."""


def make() -> gym.Env:
    """gymnasium's LunarLander-v3, continuous, without its own time limit's wrapper changed."""
    import Box2D  # noqa: F401  (fails here, with the package's name, when box2d is missing)

    return gym.make("LunarLander-v3", continuous=True)


def outcome(env: gym.Env, reward: float, terminated: bool, info: dict[str, Any]) -> tuple[bool, bool]:
    """(crashed, landed) of one step: gymnasium's -100 and +100 on the step that ends the episode."""
    return terminated and reward == CRASH_REWARD, terminated and reward == LANDED_REWARD


def random_controller(env: gym.Env, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Uniform random thrust: crashes within about 120 steps."""
    return rng.uniform(-1.0, 1.0, 2).astype(np.float32)


def heuristic_controller(env: gym.Env, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """gymnasium's scripted lander: lands on every seed tried."""
    from gymnasium.envs.box2d.lunar_lander import heuristic

    return np.asarray(heuristic(env, obs), dtype=np.float32)


def noisy_heuristic_controller(env: gym.Env, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The scripted lander with N(0, 1) noise on each action: crashes in about 85% of episodes."""
    action = heuristic_controller(env, obs, rng) + rng.normal(0.0, 1.0, 2)
    return np.clip(action, -1.0, 1.0).astype(np.float32)


TASK = ControlTask(
    env_id=ENV_ID,
    make=make,
    failure="crash",
    outcome=outcome,
    algorithm="sac",
    algorithm_kwargs={
        "tau": 0.01,
        "learning_starts": 5_000,
        "train_freq": 2,
        "gradient_steps": 1,
        "buffer_size": 300_000,
        "policy_kwargs": {"net_arch": [128, 128]},
    },
    controllers={
        "random": random_controller,
        "noisy-heuristic": noisy_heuristic_controller,
        "heuristic": heuristic_controller,
    },
    radius=5,
    far=40,
    rescuer="heuristic",
    observation_shape=(8,),
)
"""The LunarLanderContinuous task."""
