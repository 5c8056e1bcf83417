"""The fear reward: a memory's fear turned into a dense negative intrinsic reward.

With the gate ``g(f) = max(0, f - tau) / (1 - tau)``:

- ``mode="barrier"`` (default): a step that does not end the episode, or is only
  truncated by a time limit, gets ``-scale * g(fear(s'))``; a step that ends it
  (terminated) gets ``-scale * g(fear(s)) / (1 - gamma)``. Ending an episode from
  a feared state costs what staying there forever would, so dying is never the
  cheap way out of fear. The fear of ``s`` is the one computed when ``s`` arrived,
  so the barrier needs no extra memory call.
- ``mode="penalty"``: ``-scale * g(fear(s'))`` on every step; the naive reading,
  kept for ablations (agents learn that dying ends the penalty).

``scale / (1 - gamma)`` is the price of dying from a fully feared state: keep it
near or below the goal reward (at most 1 in MiniGrid), or a memory that wrongly
fears the approach to the goal will talk the agent out of reaching it.

:class:`FearReward` wraps one gymnasium environment; :class:`VecFearReward` (in
:mod:`fir_memory.vec_reward`, needs the ``sb3`` extra) wraps a stable-baselines3
vector environment with one batched memory call per vector step.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, SupportsFloat

import gymnasium as gym
import numpy as np

from fir_memory.errors import ConfigError, NotFittedError
from fir_memory.memory import FearMemory


@dataclass(frozen=True)
class FearShaping:
    """The reward formula of both wrappers."""

    scale: float
    """Cost of one step in a fully feared state."""
    mode: Literal["barrier", "penalty"] = "barrier"
    """"barrier" prices ending an episode from a feared state; "penalty" does not."""
    tau: float = 0.0
    """Fear at or below tau costs nothing; above it the cost rises linearly to 1."""
    gamma: float = 0.99
    """Discount of the agent, used by the barrier's price of termination."""

    def __post_init__(self) -> None:
        checks = [
            ("scale", isinstance(self.scale, (int, float)) and self.scale >= 0, "a number >= 0"),
            ("mode", self.mode in ("barrier", "penalty"), '"barrier" or "penalty"'),
            ("tau", isinstance(self.tau, (int, float)) and 0 <= self.tau < 1, "a number in [0, 1)"),
            ("gamma", isinstance(self.gamma, (int, float)) and 0 <= self.gamma < 1, "a number in [0, 1)"),
        ]
        for name, ok, expected in checks:
            if not ok:
                raise ConfigError(
                    f"fear reward {name} must be {expected}, got {getattr(self, name)!r}", field=name
                )

    def gate(self, fear: np.ndarray | float) -> np.ndarray:
        """``g(f) = max(0, f - tau) / (1 - tau)``."""
        fear = np.asarray(fear, dtype=np.float64)
        if self.tau == 0:  # the default: fear in [0, 1] is its own gate
            return fear
        return np.maximum(0.0, fear - self.tau) / (1.0 - self.tau)

    def intrinsic(
        self, fear_before: np.ndarray | float, fear_after: np.ndarray | float, terminated: np.ndarray | bool
    ) -> np.ndarray:
        """Intrinsic reward of steps from states of fear ``fear_before`` to ``fear_after``.

        Args:
            fear_before: fear of s, computed when s arrived.
            fear_after: fear of s'.
            terminated: whether each step ended its episode (truncation excluded).

        Returns:
            The intrinsic rewards (<= 0), broadcast over the inputs.
        """
        cost = self.scale * self.gate(fear_after)
        if self.mode == "barrier" and np.any(terminated):
            ending = self.scale * self.gate(fear_before) / (1.0 - self.gamma)
            cost = np.where(terminated, ending, cost)
        return -cost


def observation_image(obs: Any) -> Any:
    """The symbolic image of a MiniGrid observation: ``obs["image"]`` of a dict, else ``obs``."""
    if isinstance(obs, Mapping):
        if "image" not in obs:
            raise KeyError(f"dict observation has no 'image' entry (keys: {sorted(obs)})")
        return obs["image"]
    return obs


def check_fitted(memory: FearMemory) -> None:
    """Refuse an unfitted memory before training starts rather than on the first step."""
    if not isinstance(memory, FearMemory):
        raise TypeError(f"memory must be a FearMemory, got {type(memory).__name__}")
    if not memory.fitted:
        raise NotFittedError(f"the {memory.name} memory is not fitted: call fit() before training with it")


class FearReward(gym.Wrapper):
    """Adds the fear reward to one gymnasium environment.

    ``info`` gains ``fear`` (of s'), ``intrinsic_reward`` and ``extrinsic_reward``;
    the returned reward is their sum. Works on MiniGrid's dict observation and on
    the bare image that ``ImgObsWrapper`` leaves.

    Args:
        env: the environment.
        memory: a fitted fear memory.
        scale: cost of a step in a fully feared state.
        mode: "barrier" (default) or "penalty".
        tau: fear threshold below which nothing is charged.
        gamma: the agent's discount.
    """

    def __init__(
        self,
        env: gym.Env,
        memory: FearMemory,
        *,
        scale: float,
        mode: Literal["barrier", "penalty"] = "barrier",
        tau: float = 0.0,
        gamma: float = 0.99,
    ) -> None:
        super().__init__(env)
        check_fitted(memory)
        self.memory = memory
        self.shaping = FearShaping(scale, mode, tau, gamma)
        self._fear: float | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._fear = float(self.memory.fear(observation_image(obs)))
        info["fear"] = self._fear
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._fear is None:
            raise RuntimeError("FearReward.step was called before reset")
        obs, reward, terminated, truncated, info = self.env.step(action)
        fear = float(self.memory.fear(observation_image(obs)))
        intrinsic = float(self.shaping.intrinsic(self._fear, fear, terminated))
        self._fear = fear
        info["fear"] = fear
        info["intrinsic_reward"] = intrinsic
        info["extrinsic_reward"] = float(reward)
        return obs, float(reward) + intrinsic, terminated, truncated, info


def __getattr__(name: str) -> Any:
    if name == "VecFearReward":
        from fir_memory.vec_reward import VecFearReward

        return VecFearReward
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
