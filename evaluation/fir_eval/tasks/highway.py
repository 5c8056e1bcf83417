"""highway-fast: highway-env's ``highway-fast-v0``, collision avoidance with discrete meta-actions, and DQN.

Observation: the ``Kinematics`` of the ego vehicle and its 4 nearest neighbours, 5 x 5
floats (presence, x, y, vx, vy), flattened to 25. Action: ``Discrete(5)`` meta-actions
(0 lane left, 1 idle, 2 lane right, 3 faster, 4 slower). An episode lasts 30 policy
steps (the env's ``duration``) unless the ego vehicle collides.

**Failure (cost).** A collision: ``info["crashed"]`` on the step (highway-env ends the
episode there), ``info["cost"] = 1.0``, ``info["hazard"] = "collision"``. **Success**
is surviving the episode: it is cut by the time limit without a collision.

**Phobia data.** Episodes of three scripted controllers in turn, on seeds disjoint
from training and evaluation: uniform random meta-actions (collide in about 3 of 4
episodes), always ``faster`` (collides within about 20 steps) and always ``slower``
(survived every seed tried). Pairs are labelled by the rescue rule with ``slower`` as
rescuer, from copies of the environment (highway-env's envs deep-copy): in the 3 states up
to the point of no return, each of the 5 meta-actions is *avoid* where ``slower`` after it
still collides within 10 steps, else *other*; pairs at least 6 steps before a point of no
return or of an episode without a collision are *other* too. What the data teach is mostly
"slower is safe": at seed 0 (128 pairs per class) 69 of the other pairs and 3 of the avoid
pairs are ``slower``; on the 128 held-out pairs the fitted knn is least afraid of ``slower``
in 103 states, hopfield in 59 and nam in 48 (nam in 24 of ``faster``); each judges the 34
held-out ``slower`` pairs right in 0.94-0.97 of them, the other actions' in 0.56-0.83.

**Algorithm.** DQN as highway-env's documentation trains it: ``MlpPolicy`` of two
hidden layers of 256, a replay buffer of 15,000, 200 steps before learning, the target
network updated every 50 steps, exploration over the first 70% of the budget (the
preset sets the learning rate 5e-4, batch size 32 and gamma 0.8). The simulator is slow:
about 13 steps per second on one busy core.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from fir_eval.tasks import ControlTask

ENV_ID = "highway-fast-v0"
"""The harness's id of the task (highway-env's own id)."""

FASTER, SLOWER = 3, 4
"""highway-env's DiscreteMetaAction indices of the two speed changes."""


def make() -> gym.Env:
    """highway-env's highway-fast-v0 with its default config."""
    import highway_env  # noqa: F401  (registers the highway environments)

    return gym.make(ENV_ID)


def outcome(env: gym.Env, reward: float, terminated: bool, info: dict[str, Any]) -> tuple[bool, bool]:
    """(collided, False): a collision is ``info["crashed"]``; surviving is judged at the time limit."""
    return bool(info.get("crashed", False)), False


def random_controller(env: gym.Env, obs: np.ndarray, rng: np.random.Generator) -> int:
    """Uniform random meta-actions: collide in about 3 of 4 episodes."""
    return int(rng.integers(5))


def faster_controller(env: gym.Env, obs: np.ndarray, rng: np.random.Generator) -> int:
    """Always faster: collides within about 20 steps."""
    return FASTER


def slower_controller(env: gym.Env, obs: np.ndarray, rng: np.random.Generator) -> int:
    """Always slower: survived every seed tried."""
    return SLOWER


TASK = ControlTask(
    env_id=ENV_ID,
    make=make,
    failure="collision",
    outcome=outcome,
    algorithm="dqn",
    algorithm_kwargs={
        "buffer_size": 15_000,
        "learning_starts": 200,
        "train_freq": 1,
        "gradient_steps": 1,
        "target_update_interval": 50,
        "exploration_fraction": 0.7,
        "policy_kwargs": {"net_arch": [256, 256]},
    },
    controllers={"random": random_controller, "faster": faster_controller, "slower": slower_controller},
    radius=3,
    far=6,
    rescuer="slower",
    rescue_steps=10,
    snapshots=True,
    success_on_truncation=True,
    observation_shape=(25,),
)
"""The highway-fast task."""
