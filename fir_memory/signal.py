"""The shared piece under every form of fear: a memory's fear, scored once per step.

Fear acts in three forms that compose (a reward, a shield, experience), each a
small wrapper. None of them calls the memory itself: they all read the fear
that one :class:`FearSignal` (one gymnasium environment) or
:class:`~fir_memory.vec_signal.VecFearSignal` (a stable-baselines3 vector env, one
batched call per vector step) computed, so stacking them never scores an
observation twice. The signal sits under the forms; each form finds it with
:func:`find_signal`, or puts one under itself when it is given a memory::

    env = FearSignal(env, memory)
    env = FearShield(env)             # reads the signal's fear of the current view
    env = FearReward(env, scale=0.01)  # reads the fear of s and s'

Per step the signal adds ``info["fear"]`` (fear of s'), ``info["fear_before"]``
(of s) and ``info["extrinsic_reward"]`` (the environment's own reward).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, SupportsFloat, TypeVar

import gymnasium as gym

from fir_memory.errors import (
    ArgumentTypeError,
    FirMemoryError,
    NotFittedError,
    NotResetError,
    ObservationError,
)
from fir_memory.memory import FearMemory

SignalT = TypeVar("SignalT")


def observation_image(obs: Any) -> Any:
    """The symbolic image of a MiniGrid observation: ``obs["image"]`` of a dict, else ``obs``."""
    if isinstance(obs, Mapping):
        if "image" not in obs:
            raise ObservationError(f"dict observation has no 'image' entry (keys: {sorted(obs)})")
        return obs["image"]
    return obs


def check_fitted(memory: FearMemory) -> None:
    """Refuse an unfitted memory before training starts rather than on the first step."""
    if not isinstance(memory, FearMemory):
        raise ArgumentTypeError(f"memory must be a FearMemory, got {type(memory).__name__}")
    if not memory.fitted:
        raise NotFittedError(f"the {memory.name} memory is not fitted: call fit() before training with it")


def find_signal(env: Any, kind: type[SignalT]) -> SignalT | None:
    """The first wrapper of type ``kind`` down an env's wrapper chain (``.env`` or ``.venv``), or None."""
    seen = 0
    while env is not None and seen < 1000:
        if isinstance(env, kind):
            return env
        env = getattr(env, "venv", None) or getattr(env, "env", None)
        seen += 1
    return None


def signal_below(
    env: Any, memory: FearMemory | None, kind: type[SignalT], make: Any, who: str
) -> tuple[Any, SignalT]:
    """The signal a fear form reads: a new one over ``env`` when a memory is given, else the one below.

    Returns:
        The env the form should wrap and the signal it reads.
    """
    if memory is not None:
        if find_signal(env, kind) is not None:
            raise FirMemoryError(
                f"{who} was given a memory but the env already has a {kind.__name__}; "
                "pass memory=None so that the fear is scored once"
            )
        env = make(env, memory)
        return env, env
    found = find_signal(env, kind)
    if found is None:
        raise FirMemoryError(f"{who} needs a memory, or a {kind.__name__} somewhere below it")
    return env, found


class FearSignal(gym.Wrapper):
    """Scores the memory's fear of every observation of one environment, once.

    Args:
        env: the environment (MiniGrid dict observations or bare images).
        memory: a fitted fear memory.

    Attributes:
        fear: fear of the current observation (the one the agent acts on next).
    """

    def __init__(self, env: gym.Env, memory: FearMemory) -> None:
        super().__init__(env)
        check_fitted(memory)
        self.memory = memory
        self.fear: float | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.fear = float(self.memory.fear(observation_image(obs)))
        info["fear"] = self.fear
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self.fear is None:
            raise NotResetError("FearSignal.step was called before reset")
        obs, reward, terminated, truncated, info = self.env.step(action)
        before, self.fear = self.fear, float(self.memory.fear(observation_image(obs)))
        info["fear"], info["fear_before"], info["extrinsic_reward"] = self.fear, before, float(reward)
        return obs, reward, terminated, truncated, info


def add_intrinsic(info: dict[str, Any], key: str, value: float) -> None:
    """Record one fear form's part of the reward in ``info[key]`` and in ``info["intrinsic_reward"]``."""
    info[key] = value
    info["intrinsic_reward"] = info.get("intrinsic_reward", 0.0) + value
