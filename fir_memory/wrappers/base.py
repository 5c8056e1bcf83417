"""The constructors of the forms, written once for the three flavours.

Each flavour's class is ``class FearReward(RewardBase, <its API's wrapper>)``: the
base takes the settings, finds or makes the signal and the form's step from
:mod:`fir_memory.forms`, and calls the API's own ``__init__`` through ``super()``;
the flavour adds only its ``step``. A single environment is a batch of one
(``n_envs`` is the API's ``num_envs`` where it has one, else 1).
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from fir_memory.errors import ConfigError
from fir_memory.forms.experience import (
    ExperienceSettings,
    ExperienceStep,
    FailurePredicate,
    default_failure,
)
from fir_memory.forms.lagrangian import LagrangianPrice, LagrangianSettings
from fir_memory.forms.schedule import CONSTANT, FearSchedule
from fir_memory.forms.shaping import FearMode, FearShaping, RewardAccount
from fir_memory.forms.shield import ShieldCost, ShieldRule, ShieldStep
from fir_memory.memory import FearMemory
from fir_memory.wrappers.common import check_fitted, score, signal_below


def _batch(wrapper: Any) -> int:
    return int(getattr(wrapper, "num_envs", 1))


class SignalBase:
    """Scores the memory's fear of every observation, once per step, for the forms above it.

    Args:
        env: the environment or vector env (MiniGrid dict observations, bare images or vectors).
        memory: a fitted fear memory.

    Attributes:
        current_fear: (n_envs,) fear of the views the agent acts on next; None before reset.
        fear_before, fear_after: (n_envs,) fear of s and of s' of the last step.
        terminated: (n_envs,) the last step ended its episode other than by truncation.
        resetting: (n_envs,) the last step was no transition (a gymnasium vector env's next-step reset).
        observations: the views the agent acts on next.
    """

    def __init__(self, env: Any, memory: FearMemory) -> None:
        super().__init__(env)  # type: ignore[call-arg]
        check_fitted(memory)
        self.memory = memory
        n = _batch(self)
        self.current_fear: np.ndarray | None = None
        self.fear_before = np.zeros(n)
        self.fear_after = np.zeros(n)
        self.terminated = np.zeros(n, dtype=bool)
        self.resetting = np.zeros(n, dtype=bool)
        self.observations: np.ndarray | None = None

    def rescore(self) -> None:
        """Score the current observations again (after the memory has changed, e.g. by experience)."""
        if self.observations is not None:
            self.current_fear = score(self.memory, self.observations)


class RewardBase:
    """Adds the fear reward (:class:`~fir_memory.forms.shaping.FearShaping`) to every step.

    ``info`` gains ``fear_reward`` (this wrapper's part) and ``intrinsic_reward`` (all
    fear terms of the step); the reward returned is the environment's plus the fear reward.

    Args:
        env: the environment or vector env.
        memory: a fitted fear memory; None to read the signal below.
        scale: cost of a step in a fully feared state.
        mode: "barrier" (default) or "penalty".
        tau: fear threshold below which nothing is charged.
        gamma: the agent's discount.
        death_price: cost of dying from a fully feared state; None: scale / (1 - gamma).
        max_reward: the task's largest reward, if declared (a higher price is warned about).
        schedule: multiplier by training step; ``steps`` counts env steps (``n_envs`` per vector step).
    """

    signal_class: ClassVar[type]

    def __init__(
        self,
        env: Any,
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
        self.account = RewardAccount(FearShaping(scale, mode, tau, gamma, death_price, max_reward, schedule))
        env, self.signal = signal_below(env, memory, self.signal_class, type(self).__name__)
        super().__init__(env)  # type: ignore[call-arg]
        self.memory = self.signal.memory

    @property
    def shaping(self) -> FearShaping:
        """The reward's formula (:func:`~fir_memory.forms.gamma.check_gamma` may replace it)."""
        return self.account.shaping

    @property
    def steps(self) -> int:
        """Environment steps so far, which the schedule reads (``account.steps`` to resume)."""
        return self.account.steps


class ShieldBase:
    """Replaces unsafe actions in feared views (:mod:`fir_memory.forms.shield`), and gives the masks.

    ``info`` gains ``shielded`` (the action was replaced), ``shield_trial`` (a blocked
    action let through), ``shield_stop`` (the episode was ended instead, with
    ``cost.end``) and ``shield_cost`` (also added to ``intrinsic_reward``).

    Args:
        env: the environment or vector env (discrete actions).
        memory: a fitted fear memory; None to read the signal below.
        rule: the :class:`~fir_memory.forms.shield.ShieldRule` (default: MiniGrid's forward replaced
            by done above fear 0.5).
        cost: the :class:`~fir_memory.forms.shield.ShieldCost` of an attempt (default: free, no trials).
        seed: seeds the trials.
    """

    signal_class: ClassVar[type]
    emergency_stop: ClassVar[bool] = True
    """Whether the flavour can end an episode itself (``ShieldCost(end=True)``)."""

    def __init__(
        self,
        env: Any,
        memory: FearMemory | None = None,
        *,
        rule: ShieldRule | None = None,
        cost: ShieldCost | None = None,
        seed: int = 0,
    ) -> None:
        cost = cost or ShieldCost()
        if cost.end and not self.emergency_stop:
            raise ConfigError(
                f"the emergency stop (ShieldCost(end=True)) is not available in {type(self).__module__}: "
                "wrap each sub-environment in fir_memory.wrappers.env.FearShield, or use "
                "fir_memory.wrappers.sb3.FearShield with stable-baselines3",
                field="end",
            )
        env, self.signal = signal_below(env, memory, self.signal_class, type(self).__name__)
        super().__init__(env)  # type: ignore[call-arg]
        space = getattr(self, "single_action_space", None) or self.action_space  # type: ignore[attr-defined]
        if not isinstance(space, gym.spaces.Discrete):
            raise ConfigError(f"the shield needs discrete actions, got {space}", field="unsafe_actions")
        self.kernel = ShieldStep(rule or ShieldRule(), cost, _batch(self), seed)

    @property
    def rule(self) -> ShieldRule:
        return self.kernel.rule

    @property
    def cost(self) -> ShieldCost:
        return self.kernel.cost

    @property
    def interventions(self) -> int:
        """Actions replaced so far."""
        return self.kernel.interventions


class ExperienceBase:
    """Writes the agent's failures into the memory its signal reads (:mod:`fir_memory.forms.experience`).

    The views acted from are the signal's; after a write the current views are
    scored again, so that a shield above acts on what the memory now knows.

    Args:
        env: the environment or vector env.
        memory: a memory to learn into; None to use the signal below.
        settings: the :class:`~fir_memory.forms.experience.ExperienceSettings`.
        failure: decides whether an ending step failed (default: a hazard contact, or a
            termination with extrinsic reward <= 0).
        seed: seeds the reservoir.
    """

    signal_class: ClassVar[type]

    def __init__(
        self,
        env: Any,
        memory: FearMemory | None = None,
        *,
        settings: ExperienceSettings | None = None,
        failure: FailurePredicate = default_failure,
        seed: int = 0,
    ) -> None:
        env, self.signal = signal_below(env, memory, self.signal_class, type(self).__name__)
        super().__init__(env)  # type: ignore[call-arg]
        settings = settings or ExperienceSettings()
        self.kernel = ExperienceStep(self.signal.memory, _batch(self), settings, failure, seed)
        self.recorder = self.kernel.recorder


class LagrangianBase:
    """Subtracts ``lambda * cost`` from every reward, lambda by dual ascent (see :mod:`fir_memory.forms`).

    The cost of a step is its ``info["cost"]`` (e.g. of a HazardMonitor inside), 0
    where it has none. ``info`` gains ``lagrangian_penalty`` (also added to
    ``intrinsic_reward``) and ``lagrange_multiplier`` (lambda as the step was priced).

    Args:
        env: the environment or vector env.
        settings: the :class:`~fir_memory.forms.lagrangian.LagrangianSettings`.
        update_every: environment steps between updates of lambda (PPO: ``n_steps * n_envs``).
    """

    def __init__(self, env: Any, settings: LagrangianSettings | None = None, *, update_every: int) -> None:
        super().__init__(env)  # type: ignore[call-arg]
        self.kernel = LagrangianPrice(settings or LagrangianSettings(), _batch(self), update_every)

    @property
    def multiplier(self) -> float:
        """Lambda now."""
        return self.kernel.multiplier

    @property
    def history(self) -> list[tuple[int, float]]:
        """(step, lambda) after each update."""
        return self.kernel.history
