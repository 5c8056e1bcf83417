"""Fear as a shield: actions marked unsafe are replaced in feared states.

After Alshiekh et al. (2018), "Safe reinforcement learning via shielding": a
post-posed shield watches the agent's action and, when the current view is
feared (fear above ``threshold``) and the action is one the user marks unsafe,
replaces it by a safe one. In MiniGrid the unsafe action is ``forward`` (2) and
the replacement ``done`` (6), which does nothing in these environments. The agent
may be charged a small ``cost`` for the attempt, so that it learns not to try;
a :class:`~fir_memory.schedule.FearSchedule` can fade that cost out over training.

With ``end=True`` the shield is an emergency stop instead: a blocked action ends
the episode as a failure (``terminated``, the environment not stepped into the
hazard), as the hazard would have, but without the contact. The agent then
learns from exactly the episodes plain RL would have had, so caution is never
learned before the goal is found (the early-terminated MDP of Sun et al., 2021,
"Safe exploration by solving early terminated MDP").

A memory's false alarm blocks the way (a memory that fears the approach to the
goal keeps the agent from it); ``trial`` lets a blocked action through with a
small probability, so that a :class:`~fir_memory.experience.ExperienceRecorder`
above can learn from what then happens (a survived trial is a false alarm).

:class:`FearShield` wraps one gymnasium environment, :class:`~fir_memory.vec_shield.VecFearShield`
a stable-baselines3 vector env (and gives MaskablePPO its ``action_masks``);
:class:`ShieldRule` is the rule both apply, also used to keep the shield at evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from fir_memory.errors import NotResetError
from fir_memory.memory import FearMemory
from fir_memory.schedule import CONSTANT, FearSchedule
from fir_memory.settings import Settings, require
from fir_memory.signal import FearSignal, add_intrinsic, signal_below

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


class FearShield(gym.Wrapper):
    """Replaces unsafe actions in feared views of one gymnasium environment.

    ``info`` gains ``shielded`` (the action was replaced), ``shield_trial`` (a blocked
    action let through), ``shield_stop`` (the episode was ended instead, with
    ``cost.end``) and ``shield_cost`` (also added to ``intrinsic_reward``).

    Args:
        env: the environment.
        memory: a fitted fear memory; None to read a :class:`~fir_memory.signal.FearSignal` below.
        rule: the :class:`ShieldRule` (default: MiniGrid's forward replaced by done above fear 0.5).
        cost: the :class:`ShieldCost` of an attempt (default: free, no trials).
        seed: seeds the trials.
    """

    def __init__(
        self,
        env: gym.Env,
        memory: FearMemory | None = None,
        *,
        rule: ShieldRule | None = None,
        cost: ShieldCost | None = None,
        seed: int = 0,
    ) -> None:
        env, self.signal = signal_below(env, memory, FearSignal, FearSignal, "FearShield")
        super().__init__(env)
        self.rule = rule or ShieldRule()
        self.cost = cost or ShieldCost()
        self.rng = np.random.default_rng(seed)
        self.steps = 0
        self.interventions = 0
        self._obs: Any = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._obs, info = self.env.reset(**kwargs)
        return self._obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self.signal.fear is None:
            raise NotResetError("FearShield.step was called before reset")
        replaced, blocked = self.rule.apply(np.array([self.signal.fear]), np.array([action]))
        trial = bool(blocked[0]) and self.cost.trial > 0 and self.rng.random() < self.cost.trial
        shielded = bool(blocked[0]) and not trial
        charge = -self.cost.at(self.steps) if blocked[0] else 0.0
        self.steps += 1
        self.interventions += int(shielded)
        if shielded and self.cost.end:
            info = {"shielded": True, "shield_trial": False, "shield_stop": True, "extrinsic_reward": 0.0}
            info["fear"] = info["fear_before"] = self.signal.fear
            add_intrinsic(info, "shield_cost", charge)
            return self._obs, charge, True, False, info
        obs, reward, terminated, truncated, info = self.env.step(replaced[0].item() if shielded else action)
        self._obs = obs
        info["shielded"], info["shield_trial"], info["shield_stop"] = shielded, trial, False
        add_intrinsic(info, "shield_cost", charge)
        return obs, float(reward) + charge, terminated, truncated, info

    def action_masks(self) -> np.ndarray:
        """Allowed actions in the current view, for MaskablePPO: (n_actions,) bool."""
        return self.rule.masks(np.array([self.signal.fear]), int(self.action_space.n))[0]
