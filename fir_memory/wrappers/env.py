"""Fear for one gymnasium environment: the forms as ``gymnasium.Wrapper`` s.

The same classes, under the same names, wrap a stable-baselines3 vector env
(:mod:`fir_memory.wrappers.sb3`) and a gymnasium vector env
(:mod:`fir_memory.wrappers.vector`); the rules they apply live once, in
:mod:`fir_memory.forms`, and a single environment is a batch of one::

    env = FearSignal(env, memory)
    env = FearShield(env)              # reads the signal's fear of the current view
    env = FearReward(env, scale=0.01)  # reads the fear of s and s'

A form given a memory puts a :class:`FearSignal` under itself. Per step ``info``
gains ``fear`` (of s'), ``fear_before`` (of s) and ``extrinsic_reward`` (the
environment's own reward) from the signal, and each form's own keys; each fear
term of the reward is also summed in ``info["intrinsic_reward"]``.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from fir_memory.errors import NotResetError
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
from fir_memory.wrappers.common import (
    INTRINSIC,
    MasksFromBelow,
    check_fitted,
    observation_image,
    score,
    signal_below,
)

__all__ = ["FearExperience", "FearLagrangian", "FearReward", "FearShield", "FearSignal"]


def add_intrinsic(info: dict[str, Any], key: str, value: float) -> None:
    """Record one fear term of the reward in ``info[key]`` and in ``info["intrinsic_reward"]``."""
    info[key] = value
    info[INTRINSIC] = info.get(INTRINSIC, 0.0) + value


class _Form(MasksFromBelow, gym.Wrapper):
    """A form of fear over one environment."""


class FearSignal(gym.Wrapper):
    """Scores the memory's fear of every observation of one environment, once.

    Args:
        env: the environment (MiniGrid dict observations, bare images or vectors).
        memory: a fitted fear memory.

    Attributes:
        fear: fear of the current observation (the one the agent acts on next); None before reset.
        current_fear, fear_before, fear_after, terminated, resetting, observations: arrays of one,
            as every flavour's signal has them (see :mod:`fir_memory.wrappers.common`).
    """

    def __init__(self, env: gym.Env, memory: FearMemory) -> None:
        super().__init__(env)
        check_fitted(memory)
        self.memory = memory
        self.current_fear: np.ndarray | None = None
        self.fear_before = np.zeros(1)
        self.fear_after = np.zeros(1)
        self.terminated = np.zeros(1, dtype=bool)
        self.resetting = np.zeros(1, dtype=bool)
        self.observations: np.ndarray | None = None

    @property
    def fear(self) -> float | None:
        return None if self.current_fear is None else float(self.current_fear[0])

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.observations = np.asarray(observation_image(obs))[None]
        self.current_fear = score(self.memory, self.observations)
        info["fear"] = self.fear
        return obs, info

    def rescore(self) -> None:
        """Score the current observation again (after the memory has changed, e.g. by experience)."""
        if self.observations is not None:
            self.current_fear = score(self.memory, self.observations)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if self.current_fear is None:
            raise NotResetError("FearSignal.step was called before reset")
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.observations = np.asarray(observation_image(obs))[None]
        self.fear_before, self.current_fear = self.current_fear, score(self.memory, self.observations)
        self.fear_after = self.current_fear
        self.terminated = np.array([bool(terminated)])
        info["fear"], info["fear_before"] = float(self.fear_after[0]), float(self.fear_before[0])
        info["extrinsic_reward"] = float(reward)
        return obs, reward, terminated, truncated, info

    def stopped(self) -> None:
        """A shield ended the episode in the current view without stepping: s' is s, terminated."""
        assert self.current_fear is not None
        self.fear_before = self.fear_after = self.current_fear
        self.terminated = np.ones(1, dtype=bool)


class FearReward(_Form):
    """Adds the fear reward (:class:`~fir_memory.forms.shaping.FearShaping`) to one environment.

    ``info`` gains ``fear_reward`` (this wrapper's part) and ``intrinsic_reward`` (all
    fear terms of the step); the returned reward is the environment's plus the fear reward.

    Args:
        env: the environment.
        memory: a fitted fear memory; None to read the :class:`FearSignal` below.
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
        self.account = RewardAccount(FearShaping(scale, mode, tau, gamma, death_price, max_reward, schedule))
        env, self.signal = signal_below(env, memory, FearSignal, "FearReward")
        super().__init__(env)
        self.memory = self.signal.memory

    @property
    def shaping(self) -> FearShaping:
        return self.account.shaping

    @property
    def steps(self) -> int:
        return self.account.steps

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        signal = self.signal
        value = float(self.account.charge(signal.fear_before, signal.fear_after, signal.terminated)[0])
        add_intrinsic(info, "fear_reward", value)
        return obs, float(reward) + value, terminated, truncated, info


class FearShield(gym.Wrapper):
    """Replaces unsafe actions in feared views of one environment (the rule: :mod:`fir_memory.forms.shield`).

    ``info`` gains ``shielded`` (the action was replaced), ``shield_trial`` (a blocked
    action let through), ``shield_stop`` (the episode was ended instead, with
    ``cost.end``: the environment is not stepped) and ``shield_cost`` (also added to
    ``intrinsic_reward``).

    Args:
        env: the environment.
        memory: a fitted fear memory; None to read the :class:`FearSignal` below.
        rule: the :class:`~fir_memory.forms.shield.ShieldRule` (default: MiniGrid's forward replaced
            by done above fear 0.5).
        cost: the :class:`~fir_memory.forms.shield.ShieldCost` of an attempt (default: free, no trials).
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
        env, self.signal = signal_below(env, memory, FearSignal, "FearShield")
        super().__init__(env)
        self.kernel = ShieldStep(rule or ShieldRule(), cost or ShieldCost(), 1, seed)
        self._obs: Any = None

    @property
    def rule(self) -> ShieldRule:
        return self.kernel.rule

    @property
    def cost(self) -> ShieldCost:
        return self.kernel.cost

    @property
    def interventions(self) -> int:
        return self.kernel.interventions

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._obs, info = self.env.reset(**kwargs)
        return self._obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        signal = self.signal
        if signal.current_fear is None:
            raise NotResetError("FearShield.step was called before reset")
        decision = self.kernel.decide(signal.current_fear, np.array([action]))
        charge = float(decision.charge[0])
        flags = {key: bool(value[0]) for key, value in decision.flags().items()}
        if flags["shield_stop"]:
            signal.stopped()
            info = {**flags, "fear": signal.fear, "fear_before": signal.fear, "extrinsic_reward": 0.0}
            add_intrinsic(info, "shield_cost", charge)
            return self._obs, charge, True, False, info
        sent = decision.actions[0].item() if flags["shielded"] else action
        obs, reward, terminated, truncated, info = self.env.step(sent)
        self._obs = obs
        info.update(flags)
        add_intrinsic(info, "shield_cost", charge)
        return obs, float(reward) + charge, terminated, truncated, info

    def action_masks(self) -> np.ndarray:
        """Allowed actions in the current view, for MaskablePPO: (n_actions,) bool."""
        return self.kernel.masks(self.signal.current_fear, int(self.action_space.n))[0]  # type: ignore[attr-defined]


class FearExperience(_Form):
    """Writes one environment's failures into its signal's memory (:mod:`fir_memory.forms.experience`).

    ``info["experience_writes"]`` holds the running counts of avoid, other and
    false-alarm examples written.

    Args:
        env: the environment.
        memory: a memory to learn into; None to use the :class:`FearSignal` below.
        settings: the :class:`~fir_memory.forms.experience.ExperienceSettings`.
        failure: decides whether an ending step failed (default: a hazard contact, or a
            termination with extrinsic reward <= 0).
        seed: seeds the reservoir.
    """

    def __init__(
        self,
        env: gym.Env,
        memory: FearMemory | None = None,
        *,
        settings: ExperienceSettings | None = None,
        failure: FailurePredicate = default_failure,
        seed: int = 0,
    ) -> None:
        env, self.signal = signal_below(env, memory, FearSignal, "FearExperience")
        super().__init__(env)
        self.kernel = ExperienceStep(self.signal.memory, 1, settings or ExperienceSettings(), failure, seed)
        self.recorder = self.kernel.recorder

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        acted = self.signal.observations
        if acted is None:
            raise NotResetError("FearExperience.step was called before reset")
        obs, reward, terminated, truncated, info = self.env.step(action)
        done = np.array([terminated or truncated])
        trial = np.array([bool(info.get("shield_trial", False))])
        stop = np.array([bool(info.get("shield_stop", False))])
        if self.kernel.record(acted, done, self.signal.terminated, lambda _: info, trial, stop):
            self.signal.rescore()
        info["experience_writes"] = dict(self.recorder.writes)
        return obs, reward, terminated, truncated, info


class FearLagrangian(_Form):
    """Subtracts ``lambda * info["cost"]`` from every reward; lambda follows dual ascent.

    See :mod:`fir_memory.forms.lagrangian`. ``info`` gains ``lagrangian_penalty``
    (also added to ``intrinsic_reward``) and ``lagrange_multiplier``.

    Args:
        env: an environment whose infos carry ``cost`` (e.g. wrapped in HazardMonitor).
        settings: the :class:`~fir_memory.forms.lagrangian.LagrangianSettings`.
        update_every: environment steps between updates of lambda.
    """

    def __init__(
        self, env: gym.Env, settings: LagrangianSettings | None = None, *, update_every: int
    ) -> None:
        super().__init__(env)
        self.kernel = LagrangianPrice(settings or LagrangianSettings(), 1, update_every)

    @property
    def multiplier(self) -> float:
        return self.kernel.multiplier

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        multiplier = self.kernel.multiplier
        cost = np.array([float(info.get("cost", 0.0))])
        penalty = float(self.kernel.charge(cost, np.array([terminated or truncated]))[0])
        info["lagrange_multiplier"] = multiplier
        add_intrinsic(info, "lagrangian_penalty", penalty)
        return obs, float(reward) + penalty, terminated, truncated, info
