"""Fear as a shield: actions marked unsafe are replaced in feared states.

After Alshiekh et al. (2018), "Safe reinforcement learning via shielding": a
post-posed shield watches the agent's action and, when the current view is
feared (fear above ``threshold``) and the action is one the user marks unsafe,
replaces it by a safe one. In MiniGrid the unsafe action is ``forward`` (2) and
the replacement ``done`` (6), which does nothing in these environments. The agent
may be charged a small ``cost`` for the attempt, so that it learns not to try;
a :class:`~fir_memory.forms.schedule.FearSchedule` can fade that cost out over training.

With ``end=True`` the shield is an emergency stop instead: a blocked action ends
the episode as a failure (``terminated``, the environment not stepped into the
hazard), as the hazard would have, but without the contact. The agent then
learns from exactly the episodes plain RL would have had, so caution is never
learned before the goal is found (the early-terminated MDP of Sun et al., 2021,
"Safe exploration by solving early terminated MDP").

A memory's false alarm blocks the way (a memory that fears the approach to the
goal keeps the agent from it); ``trial`` lets a blocked action through with a
small probability, so that a :class:`~fir_memory.forms.experience.ExperienceRecorder`
above can learn from what then happens (a survived trial is a false alarm).

:class:`ShieldRule` is which actions are blocked where, :class:`ShieldCost` what an
attempt costs, and :class:`ShieldStep` the one step of a shield (block, trial,
stop, charge, count) for a batch of envs; the ``FearShield`` of each flavour of
:mod:`fir_memory.wrappers` is its glue, and the harness deploys the same wrapper
at evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fir_memory.errors import InvalidArgumentError, NotResetError
from fir_memory.forms.schedule import CONSTANT, FearSchedule
from fir_memory.settings import Settings, check_seed, require

MINIGRID_FORWARD = 2
MINIGRID_DONE = 6


@dataclass(frozen=True)
class ShieldRule(Settings):
    """Which actions are blocked where, and what replaces them."""

    threshold: float = 0.5
    """A view is feared when its fear is above this."""
    unsafe_actions: tuple[int, ...] = (MINIGRID_FORWARD,)
    """Actions replaced in feared views (MiniGrid: forward)."""
    replacement: int = MINIGRID_DONE
    """The safe action put in their place (MiniGrid: done, a no-op)."""

    def validate(self) -> None:
        require(self, "threshold", 0 <= self.threshold < 1, "a number in [0, 1)")
        actions = self.unsafe_actions
        indices = bool(actions) and all(action >= 0 for action in actions)
        require(self, "unsafe_actions", indices, "a non-empty list of action indices")
        unsafe = self.replacement in actions or self.replacement < 0
        require(self, "replacement", not unsafe, "an action index that is not unsafe")

    def blocked(self, fear: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Whether each (fear, action) pair is blocked: a feared view and an unsafe action."""
        return (np.asarray(fear) > self.threshold) & np.isin(actions, self.unsafe_actions)

    def apply(self, fear: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The actions with the blocked ones replaced, and which were blocked.

        Args:
            fear: (B,) fear of the views the actions are taken in.
            actions: (B,) discrete actions.

        Returns:
            (actions, blocked): a new array, and a (B,) bool mask.
        """
        actions = np.array(actions, copy=True)
        blocked = self.blocked(fear, actions)
        actions[blocked] = self.replacement
        return actions, blocked

    def masks(self, fear: np.ndarray, n_actions: int) -> np.ndarray:
        """(B, n_actions) action masks, True where allowed: unsafe actions are masked in feared views."""
        fear = np.atleast_1d(np.asarray(fear))
        allowed = np.ones((len(fear), n_actions), dtype=bool)
        unsafe = [a for a in self.unsafe_actions if a < n_actions]
        allowed[np.ix_(fear > self.threshold, unsafe)] = False
        return allowed


@dataclass(frozen=True)
class ShieldCost(Settings):
    """What an attempt at a blocked action costs, by training step."""

    cost: float = 0.0
    """Charged for each blocked attempt (0: none)."""
    schedule: FearSchedule = CONSTANT
    """Multiplier on the cost by training step (e.g. fade it out)."""
    trial: float = 0.0
    """Probability that a blocked action is let through anyway, so that experience can test the alarm."""
    end: bool = False
    """End the episode as a failure instead of replacing the action (an emergency stop)."""

    def validate(self) -> None:
        require(self, "cost", self.cost >= 0, "a number >= 0")
        require(self, "trial", 0 <= self.trial < 1, "a probability in [0, 1)")

    def at(self, step: int) -> float:
        """The cost of one blocked attempt at environment step ``step``."""
        return self.cost * self.schedule.weight(step) if self.cost else 0.0


SHIELD_INFO = ("shielded", "shield_trial", "shield_stop")
"""The flags a shield adds to every step's info, besides its ``shield_cost``."""


@dataclass(frozen=True)
class ShieldDecision:
    """What a shield did at one vector step, per env."""

    actions: np.ndarray
    """The actions sent to the environment: the policy's, with the shielded ones replaced."""
    blocked: np.ndarray
    """A feared view and an unsafe action (charged, whether shielded or let through)."""
    trial: np.ndarray
    """Blocked, but let through to test the alarm."""
    shielded: np.ndarray
    """Blocked and replaced."""
    stop: np.ndarray
    """Shielded where the cost says ``end``: the episode ends as a failure instead."""
    charge: np.ndarray = field(repr=False)
    """The (<= 0) reward each env is charged for the attempt."""

    def flags(self) -> dict[str, np.ndarray]:
        """The info flags of the step, :data:`SHIELD_INFO` by name."""
        return {"shielded": self.shielded, "shield_trial": self.trial, "shield_stop": self.stop}


class ShieldStep:
    """One step of a shield for ``n_envs`` envs at once: which actions it blocks, and what that costs.

    Args:
        rule: the :class:`ShieldRule`.
        cost: the :class:`ShieldCost`.
        n_envs: the batch size (1 for a single environment).
        seed: seeds the trials.

    Attributes:
        steps: environment steps so far (``n_envs`` per vector step), for the cost's schedule.
        interventions: actions replaced so far.
    """

    def __init__(self, rule: ShieldRule, cost: ShieldCost, n_envs: int, seed: int = 0) -> None:
        self.rule = rule
        self.cost = cost
        self.n_envs = n_envs
        self.rng = np.random.default_rng(check_seed(seed))
        self.steps = 0
        self.interventions = 0

    def decide(self, fear: np.ndarray, actions: np.ndarray, idle: np.ndarray | None = None) -> ShieldDecision:
        """Block, let through or stop the policy's actions in the views of fear ``fear``.

        Args:
            fear: (n,) fear of the views the actions are taken in.
            actions: (n,) discrete actions.
            idle: (n,) envs whose action the environment ignores this step (never blocked).

        Returns:
            The :class:`ShieldDecision`; the step count has moved on by ``n``.
        """
        actions = np.asarray(actions)
        if actions.shape != (self.n_envs,):
            raise InvalidArgumentError(
                f"the shield of {self.n_envs} env(s) was given actions of shape {actions.shape}; "
                f"expected one discrete action per env, shape ({self.n_envs},)"
            )
        blocked = self.rule.blocked(fear, actions)
        if idle is not None:
            blocked &= ~idle
        trial = np.zeros(self.n_envs, dtype=bool)
        if self.cost.trial > 0 and True in blocked.tolist():
            trial = blocked & (self.rng.random(self.n_envs) < self.cost.trial)
        shielded = blocked & ~trial
        shielded_list = shielded.tolist()  # its count costs less than a numpy sum for a few envs
        sent = actions
        if True in shielded_list:
            sent = np.where(shielded, self.rule.replacement, actions).astype(actions.dtype, copy=False)
        charge = -self.cost.at(self.steps) * blocked
        stop = shielded if self.cost.end else np.zeros(self.n_envs, dtype=bool)
        self.steps += self.n_envs
        self.interventions += shielded_list.count(True)
        return ShieldDecision(sent, blocked, trial, shielded, stop, charge)

    def masks(self, fear: np.ndarray | None, n_actions: int) -> np.ndarray:
        """(n, n_actions) allowed actions in views of fear ``fear``, for a masked policy."""
        if fear is None:
            raise NotResetError("action_masks() was called before reset: there is no view to judge yet")
        return self.rule.masks(fear, n_actions)
