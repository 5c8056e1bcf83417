"""A dense-vector danger task: CartPole states labelled by how close they are to failing.

CartPole (gymnasium's ``CartPole-v1``) fails when the pole leans more than
0.2095 rad or the cart leaves [-2.4, 2.4]. A state is labelled ``avoid`` when
``|angle| > 0.12`` or ``|x| > 2``, i.e. well on the way there, and ``other``
otherwise. The states are those a uniformly random policy visits from
gymnasium's usual start, terminal states included (so the pole's angle decides
nearly every label: such a policy rarely takes the cart past 2). This is the task the README's accuracy table
reports for dense observations, and a worked example of fitting a memory on
one's own data: the result is an ordinary :class:`~fir_memory.PhobiaDataset` of
(N, 4) float vectors for ``encoder="vector"``.

This module is the task's data only. The command that compares backends on it,
formerly ``python -m fir_memory.cartpole``, is the example
``examples/cartpole_danger.py`` of the repository::

    python examples/cartpole_danger.py --backends knn,hopfield --seeds 0 1 2 3 4
"""

from __future__ import annotations

import sys

import gymnasium as gym
import numpy as np

from fir_memory.dataset import AVOID, OTHER, PhobiaDataset
from fir_memory.errors import DataError

ANGLE_LIMIT = 0.12
"""Pole angle (rad) beyond which a state is feared."""
POSITION_LIMIT = 2.0
"""Cart position beyond which a state is feared."""


def danger_labels(states: np.ndarray) -> np.ndarray:
    """1 (avoid) where ``|angle| > 0.12`` or ``|x| > 2``, else 0, for CartPole states (N, 4)."""
    states = np.asarray(states)
    return ((np.abs(states[:, 2]) > ANGLE_LIMIT) | (np.abs(states[:, 0]) > POSITION_LIMIT)).astype(np.int64)


def cartpole_states(n: int, *, seed: int = 0) -> np.ndarray:
    """``n`` states (x, x_dot, angle, angle_dot) visited by a uniformly random policy in CartPole-v1.

    Args:
        n: how many states.
        seed: seeds the episodes and the policy.

    Returns:
        A float32 array (n, 4).
    """
    rng = np.random.default_rng(seed)
    env = gym.make("CartPole-v1")
    states: list[np.ndarray] = []
    try:
        while len(states) < n:
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
            states.append(np.asarray(obs, dtype=np.float32))
            done = False
            while not done and len(states) < n:
                obs, _, terminated, truncated, _ = env.step(int(rng.integers(2)))
                states.append(np.asarray(obs, dtype=np.float32))
                done = terminated or truncated
    finally:
        env.close()
    return np.stack(states[:n])


def danger_dataset(shots_per_class: int, *, seed: int = 0) -> PhobiaDataset:
    """A balanced labelled CartPole dataset: ``shots_per_class`` avoid and as many other states.

    Args:
        shots_per_class: states per class.
        seed: seeds the rollouts and the draw.

    Returns:
        A :class:`~fir_memory.PhobiaDataset` of float32 states (2 * shots_per_class, 4).
    """
    rng = np.random.default_rng(seed)
    pool = cartpole_states(max(2000, 12 * shots_per_class), seed=seed)
    labels = danger_labels(pool)
    chosen = []
    for cls in (AVOID, OTHER):
        members = np.flatnonzero(labels == cls)
        if len(members) < shots_per_class:  # pragma: no cover - the pool is sized for this
            raise DataError(f"only {len(members)} states of class {cls} in the pool")
        chosen.append(rng.choice(members, shots_per_class, replace=False))
    index = rng.permutation(np.concatenate(chosen))
    meta = {"source": "cartpole", "seed": seed, "angle_limit": ANGLE_LIMIT, "position_limit": POSITION_LIMIT}
    return PhobiaDataset(pool[index], labels[index], meta)


def danger_pair(
    shots_per_class: int = 64, heldout_per_class: int = 256, *, seed: int = 0
) -> tuple[PhobiaDataset, PhobiaDataset]:
    """The standard pair: data to fit on, and held-out data from other episodes (seed ``seed + 100000``)."""
    return danger_dataset(shots_per_class, seed=seed), danger_dataset(heldout_per_class, seed=seed + 100_000)


if __name__ == "__main__":
    sys.exit("python -m fir_memory.cartpole moved out of the library: run python examples/cartpole_danger.py")
