"""Fear as a reward: a memory's fear turned into a dense negative intrinsic reward.

With the gate ``g(f) = max(0, f - tau) / (1 - tau)``:

- ``mode="barrier"`` (default): a step that does not end the episode, or is only
  truncated by a time limit, gets ``-scale * g(fear(s'))``; a step that ends it
  (terminated) gets ``-price * g(fear(s))``, the *price of death*. By default the
  price is ``scale / (1 - gamma)``: ending an episode from a feared state costs
  what staying there forever would, so dying is never the cheap way out of fear.
  The fear of ``s`` is the one computed when ``s`` arrived, so the barrier needs
  no extra memory call.
- ``mode="penalty"``: ``-scale * g(fear(s'))`` on every step; the naive reading,
  kept for ablations (agents learn that dying ends the penalty).

How to choose the price: it is what the agent believes a death from a fully
feared state costs, against a goal worth ``max_reward`` (1 in MiniGrid, less
the time it took). At or above the goal's worth, a memory that wrongly fears the
approach to the goal talks the agent out of reaching it, and an agent that has
not yet found the goal learns to sit out its episodes; so give ``death_price``
explicitly, below the goal's worth (e.g. 0.1 to 0.5 of it), or declare
``max_reward`` and be warned when the price exceeds it.

A :class:`~fir_memory.schedule.FearSchedule` multiplies the whole fear reward by
a weight that depends on the training step (phase in, anneal out).

:class:`FearReward` wraps one gymnasium environment; :class:`VecFearReward` (in
:mod:`fir_memory.vec_reward`, needs the ``sb3`` extra) wraps a stable-baselines3
vector environment. Both read the fear a signal computed once per step (see
:mod:`fir_memory.signal`).
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass
from typing import Any, Literal, SupportsFloat

import gymnasium as gym
import numpy as np

from fir_memory.errors import ConfigError
from fir_memory.memory import FearMemory
from fir_memory.schedule import CONSTANT, FearSchedule
from fir_memory.signal import FearSignal, add_intrinsic, check_fitted, observation_image, signal_below

__all__ = [
    "DeathPriceWarning",
    "FearReward",
    "FearShaping",
    "GammaMismatchWarning",
    "agent_gamma",
    "check_fitted",
    "check_gamma",
    "observation_image",
]


class DeathPriceWarning(UserWarning):
    """The barrier's price of death exceeds the largest reward the task pays."""


class GammaMismatchWarning(UserWarning):
    """A fear reward prices death with a discount other than the agent's."""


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
    """Discount of the agent, used by the default price of death."""
    death_price: float | None = None
    """Cost of ending an episode from a fully feared state (barrier mode); None: scale / (1 - gamma)."""
    max_reward: float | None = None
    """The largest extrinsic reward of an episode, if declared: a price above it is warned about."""
    schedule: FearSchedule = CONSTANT
    """Multiplier on the fear reward by training step."""

    def __post_init__(self) -> None:
        checks = [
            ("scale", _number(self.scale) and self.scale >= 0, "a number >= 0"),
            ("mode", self.mode in ("barrier", "penalty"), '"barrier" or "penalty"'),
            ("tau", _number(self.tau) and 0 <= self.tau < 1, "a number in [0, 1)"),
            ("gamma", _number(self.gamma) and 0 <= self.gamma < 1, "a number in [0, 1)"),
            ("death_price", self.death_price is None or (_number(self.death_price) and self.death_price >= 0),
             "a number >= 0 or None"),
            ("max_reward", self.max_reward is None or (_number(self.max_reward) and self.max_reward > 0),
             "a positive number or None"),
            ("schedule", isinstance(self.schedule, FearSchedule), "a FearSchedule"),
        ]  # fmt: skip
        for name, ok, expected in checks:
            if not ok:
                raise ConfigError(
                    f"fear reward {name} must be {expected}, got {getattr(self, name)!r}", field=name
                )
        if self.mode == "barrier" and self.max_reward is not None and self.price > self.max_reward:
            warnings.warn(
                f"the barrier's price of death {self.price:g} (scale / (1 - gamma) unless death_price is "
                f"set) exceeds the largest task reward {self.max_reward:g}: an agent that has not found the "
                "goal yet may learn to sit out its episodes; set death_price below it",
                DeathPriceWarning,
                stacklevel=3,
            )

    @property
    def price(self) -> float:
        """What ending an episode from a fully feared state costs in barrier mode."""
        return self.scale / (1.0 - self.gamma) if self.death_price is None else float(self.death_price)

    def gate(self, fear: np.ndarray | float) -> np.ndarray:
        """``g(f) = max(0, f - tau) / (1 - tau)``."""
        fear = np.asarray(fear, dtype=np.float64)
        if self.tau == 0:  # the default: fear in [0, 1] is its own gate
            return fear
        return np.maximum(0.0, fear - self.tau) / (1.0 - self.tau)

    def intrinsic(
        self,
        fear_before: np.ndarray | float,
        fear_after: np.ndarray | float,
        terminated: np.ndarray | bool,
        step: int = 0,
    ) -> np.ndarray:
        """Intrinsic reward of steps from states of fear ``fear_before`` to ``fear_after``.

        Args:
            fear_before: fear of s, computed when s arrived.
            fear_after: fear of s'.
            terminated: whether each step ended its episode (truncation excluded).
            step: environment steps of training so far, for the schedule.

        Returns:
            The intrinsic rewards (<= 0), broadcast over the inputs.
        """
        weight = self.schedule.weight(step)
        cost = self.scale * self.gate(fear_after)
        if self.mode == "barrier" and np.any(terminated):
            ending = self.price * self.gate(fear_before)
            cost = np.where(terminated, ending, cost)
        return -weight * cost


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)


class FearReward(gym.Wrapper):
    """Adds the fear reward to one gymnasium environment.

    ``info`` gains ``fear`` (of s'), ``fear_reward`` (this wrapper's part),
    ``intrinsic_reward`` (all fear terms of the step) and ``extrinsic_reward``; the
    returned reward is the environment's plus the fear reward. Works on MiniGrid's
    dict observation and on the bare image that ``ImgObsWrapper`` leaves.

    Args:
        env: the environment.
        memory: a fitted fear memory; None to read a :class:`~fir_memory.signal.FearSignal` below.
        scale: cost of a step in a fully feared state.
        mode: "barrier" (default) or "penalty".
        tau: fear threshold below which nothing is charged.
        gamma: the agent's discount.
        death_price: cost of dying from a fully feared state; None: scale / (1 - gamma).
        max_reward: the task's largest reward, if declared (a higher price is warned about).
        schedule: multiplier by training step; ``steps`` counts this env's steps.
    """

    def __init__(
        self,
        env: gym.Env,
        memory: FearMemory | None = None,
        *,
        scale: float,
        mode: Literal["barrier", "penalty"] = "barrier",
        tau: float = 0.0,
        gamma: float = 0.99,
        death_price: float | None = None,
        max_reward: float | None = None,
        schedule: FearSchedule = CONSTANT,
    ) -> None:
        self.shaping = FearShaping(scale, mode, tau, gamma, death_price, max_reward, schedule)
        env, self.signal = signal_below(env, memory, FearSignal, FearSignal, "FearReward")
        super().__init__(env)
        self.memory = self.signal.memory
        self.steps = 0

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        value = float(self.shaping.intrinsic(info["fear_before"], info["fear"], terminated, self.steps))
        self.steps += 1
        add_intrinsic(info, "fear_reward", value)
        return obs, float(reward) + value, terminated, truncated, info


def agent_gamma(agent: Any) -> float:
    """The discount an agent uses: a number as it is, or a stable-baselines3 model's ``gamma``.

    Args:
        agent: a float in [0, 1), or an object with a ``gamma`` attribute (any SB3 algorithm).

    Returns:
        The discount.
    """
    gamma = agent if isinstance(agent, (int, float)) and not isinstance(agent, bool) else None
    if gamma is None:
        gamma = getattr(agent, "gamma", None)
    if not _number(gamma) or not 0 <= float(gamma) <= 1:  # type: ignore[arg-type]
        raise TypeError(f"expected a discount in [0, 1] or an agent with a gamma, got {type(agent).__name__}")
    return float(gamma)  # type: ignore[arg-type]


def fear_rewards(env: Any) -> list[Any]:
    """The fear reward wrappers (anything holding a :class:`FearShaping` as ``shaping``) in an env.

    Walks the wrapper chain (``.env`` of gymnasium wrappers, ``.venv`` of SB3 ones)
    and the sub-environments of in-process vector envs (``.envs`` of SB3's
    ``DummyVecEnv`` and gymnasium's ``SyncVectorEnv``); wrappers inside other
    processes (``SubprocVecEnv``, ``AsyncVectorEnv``) are not seen.
    """
    found: list[Any] = []
    stack, seen = [env], set()
    while stack:
        current = stack.pop()
        if current is None or id(current) in seen or len(seen) > 10_000:
            continue
        seen.add(id(current))
        # Own attributes only: SB3's wrappers forward unknown attributes to the env they wrap.
        own = getattr(current, "__dict__", {})
        if isinstance(own.get("shaping"), FearShaping):
            found.append(current)
        stack.extend(own.get("envs") or [])
        stack.append(own.get("venv") or own.get("env"))
    return found


def check_gamma(env: Any, agent: Any = None, *, fix: bool = False) -> list[Any]:
    """Warn where a fear reward's price of death assumes a discount other than the agent's.

    The barrier's default price of death is ``scale / (1 - gamma)``, what staying in a
    feared state forever costs *under the agent's discount*; with another gamma the
    price is wrong (0.99 against an agent's 0.9 prices death ten times too high). A
    wrapper whose ``death_price`` is given explicitly, or in penalty mode, does not use
    gamma and is left alone.

    Args:
        env: an env or vector env with fear rewards somewhere in it, or a stable-baselines3
            model (its ``get_env()`` and ``gamma`` are then used).
        agent: the agent's discount or an object with ``gamma``; None when ``env`` is the model.
        fix: set each mismatched wrapper's gamma to the agent's instead of warning.

    Returns:
        The fear reward wrappers whose gamma differed from the agent's.
    """
    if agent is None:
        agent, env = env, env.get_env() if hasattr(env, "get_env") else None
        if env is None:
            raise TypeError("check_gamma(model) needs a stable-baselines3 model with an env; else pass both")
    gamma = agent_gamma(agent)
    mismatched = []
    for wrapper in fear_rewards(env):
        shaping: FearShaping = wrapper.shaping
        if shaping.mode != "barrier" or shaping.death_price is not None or shaping.gamma == gamma:
            continue
        mismatched.append(wrapper)
        if fix:
            wrapper.shaping = dataclasses.replace(shaping, gamma=gamma)
            continue
        meant = shaping.scale / (1 - gamma) if gamma < 1 else float("inf")
        warnings.warn(
            f"{type(wrapper).__name__} prices death with gamma={shaping.gamma:g} but the agent discounts "
            f"by {gamma:g}: its price of death scale / (1 - gamma) is {shaping.price:g} where {meant:g} "
            "was meant. Pass the agent's gamma to the wrapper, or check_gamma(..., fix=True)",
            GammaMismatchWarning,
            stacklevel=2,
        )
    return mismatched


def __getattr__(name: str) -> Any:
    if name == "VecFearReward":
        from fir_memory.vec_reward import VecFearReward

        return VecFearReward
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
