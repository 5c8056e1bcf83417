"""The agent's discount against the fear rewards' price of death: :func:`check_gamma`.

The barrier's default price of death is ``scale / (1 - gamma)``, what staying in a
feared state forever costs under the agent's discount; a fear reward built with
another gamma than the agent's prices death wrongly. :func:`check_gamma` finds
every fear reward in an env (any flavour of :mod:`fir_memory.wrappers`) and warns,
or fixes it.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any

import numpy as np

from fir_memory.errors import ArgumentTypeError
from fir_memory.forms.shaping import FearShaping, RewardAccount


class GammaMismatchWarning(UserWarning):
    """A fear reward prices death with a discount other than the agent's."""


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)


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
    """The fear reward wrappers (anything holding a :class:`RewardAccount` as ``account``) in an env.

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
        if isinstance(own.get("account"), RewardAccount):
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
        shaping: FearShaping = wrapper.account.shaping
        if shaping.mode != "barrier" or shaping.death_price is not None or shaping.gamma == gamma:
            continue
        mismatched.append(wrapper)
        if fix:
            wrapper.account.shaping = dataclasses.replace(shaping, gamma=gamma)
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
