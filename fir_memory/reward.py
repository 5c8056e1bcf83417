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

The formula itself is :class:`~fir_memory.shaping.FearShaping` (re-exported
here). A :class:`~fir_memory.schedule.FearSchedule` multiplies the whole fear reward by
a weight that depends on the training step (phase in, anneal out).

:class:`FearReward` wraps one gymnasium environment; :class:`VecFearReward` (in
:mod:`fir_memory.vec_reward`, needs the ``sb3`` extra) wraps a stable-baselines3
vector environment. Both read the fear a signal computed once per step (see
:mod:`fir_memory.signal`).
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from fir_memory.errors import ArgumentTypeError
from fir_memory.memory import FearMemory
from fir_memory.schedule import CONSTANT, FearSchedule
from fir_memory.shaping import DeathPriceWarning, FearMode, FearShaping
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


class GammaMismatchWarning(UserWarning):
    """A fear reward prices death with a discount other than the agent's."""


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
        mode: FearMode = "barrier",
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
        raise ArgumentTypeError(
            f"expected a discount in [0, 1] or an agent with a gamma, got {type(agent).__name__}"
        )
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
            raise ArgumentTypeError(
                "check_gamma(model) needs a stable-baselines3 model with an env; else pass both"
            )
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
    # VecFearReward lives in fir_memory.vec_reward (it needs the sb3 extra); it is also found here,
    # where the README's first example and older code import it. vec_reward imports FearShaping from
    # fir_memory.shaping, not from here, so this lazy import closes no circle.
    if name == "VecFearReward":
        from fir_memory.vec_reward import VecFearReward

        return VecFearReward
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
