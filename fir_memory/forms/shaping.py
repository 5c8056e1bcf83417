"""The fear reward's formula, shared by every wrapper that pays it.

With the gate ``g(f) = max(0, f - tau) / (1 - tau)``, ``mode="barrier"`` charges
``-scale * g(fear(s'))`` for a step that does not end the episode and
``-price * g(fear(s))`` for one that terminates it; ``mode="penalty"`` charges
``-scale * g(fear(s'))`` on every step.

- ``mode="barrier"`` (default): the price of death is by default
  ``scale / (1 - gamma)``: ending an episode from a feared state costs what staying
  there forever would, so dying is never the cheap way out of fear. The fear of
  ``s`` is the one computed when ``s`` arrived, so the barrier needs no extra
  memory call.
- ``mode="penalty"``: the naive reading, kept for ablations (agents learn that
  dying ends the penalty).

How to choose the price: it is what the agent believes a death from a fully
feared state costs, against a goal worth ``max_reward`` (1 in MiniGrid, less the
time it took). At or above the goal's worth, a memory that wrongly fears the
approach to the goal talks the agent out of reaching it, and an agent that has
not yet found the goal learns to sit out its episodes; so give ``death_price``
explicitly, below the goal's worth (e.g. 0.1 to 0.5 of it), or declare
``max_reward`` and be warned when the price exceeds it.

:class:`FearShaping` is the formula, :class:`RewardAccount` charges it step after
step (every ``FearReward`` of :mod:`fir_memory.wrappers` uses one), and
:func:`check_fear_reward` is its rules, which the evaluation harness's config
applies to its own fields too, so that each rule is written once.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from fir_memory.forms.schedule import CONSTANT, FearSchedule
from fir_memory.settings import Settings, require

FearMode = Literal["barrier", "penalty"]
"""How fear is charged: "barrier" prices ending an episode from a feared state; "penalty" does not."""


def check_fear_reward(settings: Any, *, scale: str = "scale", tau: str = "tau", gamma: str = "gamma") -> None:
    """The fear reward's rules, applied to the fields of ``settings`` of the given names.

    Args:
        settings: a :class:`~fir_memory.settings.Settings` with these fields.
        scale: the field of the cost of a fully feared step (a number >= 0).
        tau: the field of the fear threshold (in [0, 1)).
        gamma: the field of the agent's discount (in [0, 1)).

    Raises:
        ConfigError: a field breaks its rule; the error names it.
    """
    require(settings, scale, getattr(settings, scale) >= 0, "a number >= 0")
    require(settings, tau, 0 <= getattr(settings, tau) < 1, "a number in [0, 1)")
    require(settings, gamma, 0 <= getattr(settings, gamma) < 1, "a number in [0, 1)")


class DeathPriceWarning(UserWarning):
    """The barrier's price of death exceeds the largest reward the task pays."""


@dataclass(frozen=True)
class FearShaping(Settings):
    """The reward formula of the fear reward wrappers."""

    scale: float
    """Cost of one step in a fully feared state."""
    mode: FearMode = "barrier"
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
        super().__post_init__()
        if self.mode == "barrier" and self.max_reward is not None and self.price > self.max_reward:
            warnings.warn(
                f"the barrier's price of death {self.price:g} (scale / (1 - gamma) unless death_price is "
                f"set) exceeds the largest task reward {self.max_reward:g}: an agent that has not found the "
                "goal yet may learn to sit out its episodes; set death_price below it",
                DeathPriceWarning,
                stacklevel=3,
            )

    def validate(self) -> None:
        check_fear_reward(self)
        if self.death_price is not None:
            require(self, "death_price", self.death_price >= 0, "a number >= 0 or None")
        if self.max_reward is not None:
            require(self, "max_reward", self.max_reward > 0, "a positive number or None")

    def fields(self) -> dict[str, Any]:
        """The settings by name, as the reward wrappers take them."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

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
        if self.mode == "barrier" and _any(terminated):
            ending = self.price * self.gate(fear_before)
            cost = np.where(terminated, ending, cost)
        return -cost if weight == 1.0 else -weight * cost  # the same bits; one numpy call fewer


class RewardAccount:
    """The fear reward of consecutive vector steps: the formula, and the step count its schedule reads.

    Args:
        shaping: the :class:`FearShaping`.
    """

    def __init__(self, shaping: FearShaping) -> None:
        self.shaping = shaping
        self.steps = 0

    def charge(
        self,
        fear_before: np.ndarray,
        fear_after: np.ndarray,
        terminated: np.ndarray,
        resetting: np.ndarray | None = None,
    ) -> np.ndarray:
        """The intrinsic rewards of one vector step, then the count moves on by its size.

        Args:
            fear_before: (n,) fear of s.
            fear_after: (n,) fear of s'.
            terminated: (n,) whether each step ended its episode (truncation excluded).
            resetting: (n,) steps that were no transition (a next-step reset): they earn 0.

        Returns:
            (n,) float64 intrinsic rewards (<= 0).
        """
        intrinsic = self.shaping.intrinsic(fear_before, fear_after, terminated, self.steps)
        if resetting is not None and True in resetting.tolist():
            intrinsic = np.where(resetting, 0.0, intrinsic)
        self.steps += len(intrinsic)
        return intrinsic


def _any(flags: np.ndarray | bool) -> bool:
    """Whether any flag is set: for a vector step's few envs a list's search costs a fraction of a
    numpy reduction, whose first call after the agent's own work takes some 20 µs."""
    if type(flags) is np.ndarray and flags.ndim == 1:
        return True in flags.tolist()
    return bool(np.any(flags))
