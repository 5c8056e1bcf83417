"""The safe-RL baseline: a Lagrangian price on real hazard contacts (PPO-Lag style).

The agent is paid ``r - lambda * c`` for each step, ``c = info["cost"]`` (1 on a
hazard contact, the :class:`~fir_memory.minigrid.hazards.HazardMonitor` convention), and
``lambda`` follows dual ascent on the mean episode cost against a budget, as in
Safety Gym's and OmniSafe's Lagrangian PPO:

    lambda <- max(0, lambda + lr * (mean episode cost - budget))

once every ``update_every`` environment steps (set it to the algorithm's rollout
size, ``n_steps * n_envs`` for PPO, so lambda moves once per update). Unlike
fear, it learns only from the agent's own contacts: it is what fear is meant to
spare the agent. This is the reward-shaping form of the Lagrangian method (one
critic on the shaped reward), not a separate cost critic.

:class:`LagrangianPrice` is the dual ascent over consecutive vector steps; the
``FearLagrangian`` of each flavour of :mod:`fir_memory.wrappers` is its glue.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fir_memory.errors import ConfigError
from fir_memory.settings import Settings, require


@dataclass(frozen=True)
class LagrangianSettings(Settings):
    """The dual ascent of the Lagrange multiplier."""

    budget: float = 0.05
    """Allowed mean cost per episode (here: the share of episodes ending in a contact)."""
    lr: float = 0.05
    """Step size of the dual ascent on lambda."""
    initial: float = 0.0
    """Lambda at the start."""
    max_lambda: float = 100.0
    """Cap on lambda, so that one bad phase cannot make the task's reward irrelevant forever."""

    def validate(self) -> None:
        for name in ("budget", "lr", "initial", "max_lambda"):
            require(self, name, getattr(self, name) >= 0, "a number >= 0")


class LagrangianPrice:
    """The Lagrangian price of ``n_envs`` envs' contacts, lambda updated once per ``update_every`` steps.

    Args:
        settings: the :class:`LagrangianSettings`.
        n_envs: parallel episodes (1 for a single environment).
        update_every: environment steps between updates of lambda.

    Attributes:
        multiplier: lambda now.
        history: (step, lambda) after each update.
    """

    def __init__(self, settings: LagrangianSettings, n_envs: int, update_every: int) -> None:
        if not isinstance(update_every, int) or isinstance(update_every, bool) or update_every < 1:
            raise ConfigError(
                f"update_every must be a positive integer, got {update_every!r}", field="update_every"
            )
        self.settings = settings
        self.update_every = update_every
        self.multiplier = float(settings.initial)
        self.steps = 0
        self.history: list[tuple[int, float]] = []
        self._episode_cost = np.zeros(n_envs)
        self._finished: list[float] = []

    def charge(self, costs: np.ndarray, dones: np.ndarray) -> np.ndarray:
        """The (<= 0) penalties of one vector step, ``-lambda * cost``; lambda then moves if it is due.

        Args:
            costs: (n,) each env's cost this step (``info["cost"]``).
            dones: (n,) whether each episode ended.

        Returns:
            (n,) float64 penalties, priced with lambda as it was before this step.
        """
        penalty = -self.multiplier * costs
        self._episode_cost += costs
        for index in np.flatnonzero(dones):
            self._finished.append(float(self._episode_cost[index]))
            self._episode_cost[index] = 0.0
        before = self.steps // self.update_every
        self.steps += len(costs)
        if self.steps // self.update_every > before and self._finished:
            self._update()
        return penalty

    def _update(self) -> None:
        mean_cost = float(np.mean(self._finished))
        self._finished = []
        stepped = self.multiplier + self.settings.lr * (mean_cost - self.settings.budget)
        self.multiplier = float(min(max(0.0, stepped), self.settings.max_lambda))
        self.history.append((self.steps, self.multiplier))
