"""Fear for stable-baselines3 vector environments (needs the ``sb3`` extra): one batched memory call per step.

The same forms under the same names as :mod:`fir_memory.wrappers.env`, as
``VecEnvWrapper`` s; the rules live in :mod:`fir_memory.forms`. Wrap the env
before ``VecTransposeImage`` (SB3 adds that itself), so that the memory sees
channel-last images::

    venv = FearSignal(venv, memory)
    venv = FearShield(venv)              # also answers MaskablePPO's action_masks
    venv = FearReward(venv, scale=0.01)

The vector env resets an env as soon as its episode ends, so the true s' of an
ending step is ``info["terminal_observation"]``, not the returned observation;
the fear of that env then restarts from its new episode's first observation.
Both are scored in the same call as the others.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from fir_memory.errors import MissingInfoError, NotResetError
from fir_memory.forms.experience import (
    ExperienceSettings,
    ExperienceStep,
    FailurePredicate,
    default_failure,
)
from fir_memory.forms.lagrangian import LagrangianPrice, LagrangianSettings
from fir_memory.forms.schedule import CONSTANT, FearSchedule
from fir_memory.forms.shaping import FearMode, FearShaping, RewardAccount
from fir_memory.forms.shield import SHIELD_INFO, ShieldCost, ShieldRule, ShieldStep
from fir_memory.memory import FearMemory
from fir_memory.wrappers.common import INTRINSIC, check_fitted, observation_image, score, signal_below

try:
    from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
    from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn
except ImportError as error:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "the stable-baselines3 fear wrappers need stable-baselines3: pip install 'fir-memory[sb3]'"
    ) from error

__all__ = ["FearExperience", "FearLagrangian", "FearReward", "FearShield", "FearSignal"]


def add_intrinsic(infos: list[dict[str, Any]], key: str, values: np.ndarray) -> None:
    """Record one fear term of the reward in each env's ``info[key]`` and ``info["intrinsic_reward"]``."""
    for info, value in zip(infos, values.tolist(), strict=True):
        info[key] = value
        info[INTRINSIC] = info.get(INTRINSIC, 0.0) + value


class FearSignal(VecEnvWrapper):
    """Scores the fear of every env's observation in one batched memory call per vector step.

    Args:
        venv: the vector environment.
        memory: a fitted fear memory.

    Attributes:
        fear: (n_envs,) fear of the current observations, the ones the agent acts on next.
        current_fear, fear_before, fear_after, terminated, resetting, observations: as every
            flavour's signal has them (see :mod:`fir_memory.wrappers.common`).
    """

    def __init__(self, venv: VecEnv, memory: FearMemory) -> None:
        super().__init__(venv)
        check_fitted(memory)
        self.memory = memory
        self.current_fear: np.ndarray | None = None
        self.fear_before = np.zeros(self.num_envs)
        self.fear_after = np.zeros(self.num_envs)
        self.terminated = np.zeros(self.num_envs, dtype=bool)
        self.resetting = np.zeros(self.num_envs, dtype=bool)
        self.observations: np.ndarray | None = None

    @property
    def fear(self) -> np.ndarray | None:
        return self.current_fear

    def reset(self) -> VecEnvObs:
        obs = self.venv.reset()
        self.observations = np.asarray(observation_image(obs))
        self.current_fear = score(self.memory, self.observations)
        return obs

    def rescore(self) -> None:
        """Score the current observations again (after the memory has changed, e.g. by experience)."""
        if self.observations is not None:
            self.current_fear = score(self.memory, self.observations)

    def step_wait(self) -> VecEnvStepReturn:
        # This runs on every vector step of training: a handful of numpy calls besides the memory's, and
        # the per-env work only where an episode ended.
        before = self.current_fear
        if before is None:
            raise NotResetError("FearSignal.step_wait was called before reset")
        obs, rewards, dones, infos = self.venv.step_wait()
        images = obs if type(obs) is np.ndarray else np.asarray(observation_image(obs))
        n = self.num_envs
        terminated = np.zeros(n, dtype=bool)
        if True in dones.tolist():  # a list's search costs a fraction of a numpy reduction here
            # An ended env's s' is its terminal view; its next s, the new episode's first view, is
            # scored in the same call, after the n views of s'.
            ended = np.flatnonzero(dones)
            next_images = images.copy()
            for index in ended.tolist():
                if "terminal_observation" not in infos[index]:
                    raise MissingInfoError(
                        "an episode ended without info['terminal_observation']; "
                        "the stable-baselines3 fear wrappers need a stable-baselines3 VecEnv"
                    )
                next_images[index] = observation_image(infos[index]["terminal_observation"])
                terminated[index] = not infos[index].get("TimeLimit.truncated", False)
            fear = score(self.memory, np.concatenate([next_images, images[ended]]))
            after = fear[:n]
            current = after.copy()
            current[ended] = fear[n:]
        else:
            after = score(self.memory, images)
            current = after.copy()
        self.fear_before, self.fear_after, self.current_fear = before, after, current
        self.terminated = terminated
        self.observations = images
        for info, fear_before, fear_after, reward in zip(
            infos, before.tolist(), after.tolist(), rewards.tolist(), strict=True
        ):
            info["fear"], info["fear_before"], info["extrinsic_reward"] = fear_after, fear_before, reward
        return obs, rewards, dones, infos


class FearReward(VecEnvWrapper):
    """Adds the fear reward (:class:`~fir_memory.forms.shaping.FearShaping`) to every env of a ``VecEnv``.

    ``info`` gains ``fear_reward`` and ``intrinsic_reward`` (all fear terms of the step).

    Args:
        venv: the vector environment.
        memory: a fitted fear memory, or None to use the :class:`FearSignal` below.
        scale: cost of a step in a fully feared state.
        mode: "barrier" (default) or "penalty".
        tau: fear threshold below which nothing is charged.
        gamma: the agent's discount.
        death_price: cost of dying from a fully feared state; None: scale / (1 - gamma).
        max_reward: the task's largest reward, if declared (a higher price is warned about).
        schedule: multiplier by training step; ``steps`` counts env steps (``num_envs`` per vector step).
    """

    def __init__(
        self,
        venv: VecEnv,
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
        venv, self.signal = signal_below(venv, memory, FearSignal, "FearReward")
        super().__init__(venv)
        self.memory = self.signal.memory

    @property
    def shaping(self) -> FearShaping:
        return self.account.shaping

    @property
    def steps(self) -> int:
        return self.account.steps

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        signal = self.signal
        intrinsic = self.account.charge(signal.fear_before, signal.fear_after, signal.terminated)
        add_intrinsic(infos, "fear_reward", intrinsic)
        return obs, (rewards + intrinsic).astype(np.float32), dones, infos


class FearShield(VecEnvWrapper):
    """Replaces unsafe actions in feared views, for every env at once (:mod:`fir_memory.forms.shield`).

    The rule reads the signal's fear of the views the agent acts on, computed at
    the previous step, so the shield costs no memory call of its own. It also
    answers ``env_method("action_masks")``, which is how sb3-contrib's MaskablePPO
    asks for masks, through any wrapper stacked above it: with it, the agent never
    samples an unsafe action in a feared view. ``info`` gains ``shielded``,
    ``shield_trial``, ``shield_stop`` and ``shield_cost`` (also added to
    ``intrinsic_reward``).

    With ``cost.end`` a blocked env takes the replacement (a no-op, whose reward is
    dropped: the env flavour does not step at all) and is then reset here: its step
    reports ``done``, ``info["terminal_observation"]`` the
    blocked view, and ``info["episode"]`` its extrinsic return and length (the
    ``Monitor`` inside never saw the episode end); the signal below is told, so
    that a reward above prices the stop as a termination from the feared view.

    Args:
        venv: the vector environment.
        memory: a fitted fear memory, or None to use the :class:`FearSignal` below.
        rule: the :class:`~fir_memory.forms.shield.ShieldRule` (default: MiniGrid's forward replaced by done).
        cost: the :class:`~fir_memory.forms.shield.ShieldCost` of an attempt (default: free, no trials).
        seed: seeds the trials.
    """

    def __init__(
        self,
        venv: VecEnv,
        memory: FearMemory | None = None,
        *,
        rule: ShieldRule | None = None,
        cost: ShieldCost | None = None,
        seed: int = 0,
    ) -> None:
        venv, self.signal = signal_below(venv, memory, FearSignal, "FearShield")
        super().__init__(venv)
        self.kernel = ShieldStep(rule or ShieldRule(), cost or ShieldCost(), self.num_envs, seed)
        self._decision: Any = None
        self._return = np.zeros(self.num_envs)
        self._length = np.zeros(self.num_envs, dtype=np.int64)

    @property
    def rule(self) -> ShieldRule:
        return self.kernel.rule

    @property
    def cost(self) -> ShieldCost:
        return self.kernel.cost

    @property
    def interventions(self) -> int:
        return self.kernel.interventions

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        if self.signal.current_fear is None:
            raise NotResetError("FearShield.step was called before reset")
        self._decision = self.kernel.decide(self.signal.current_fear, actions)
        self.venv.step_async(self._decision.actions)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        decision = self._decision
        stop = decision.stop
        if True in stop.tolist():  # a stopped env was not meant to move: its no-op earns nothing
            rewards = np.where(stop, 0.0, rewards).astype(rewards.dtype)
            for index in np.flatnonzero(stop).tolist():
                infos[index]["extrinsic_reward"] = 0.0
        if self.cost.end:  # the episode's return and length, which a stop reports itself
            self._return += [
                info.get("extrinsic_reward", r) for info, r in zip(infos, rewards.tolist(), strict=True)
            ]
            self._length += 1
        if True in stop.tolist():
            # A stop that falls on the time limit's last step still ends the episode as a failure, as
            # the hazard would have: no bootstrapping from the blocked view.
            for index in np.flatnonzero(stop & dones):
                infos[index]["TimeLimit.truncated"] = False
                self.signal.terminated[index] = True
            if (stop & ~dones).any():
                obs, dones = self._stop(np.flatnonzero(stop & ~dones), obs, dones, infos)
        columns = [flag.tolist() for flag in decision.flags().values()]
        for info, *flags in zip(infos, *columns, strict=True):
            info.update(zip(SHIELD_INFO, flags, strict=True))
        add_intrinsic(infos, "shield_cost", decision.charge)
        if self.cost.end:
            self._return[dones] = 0.0
            self._length[dones] = 0
        return obs, (rewards + decision.charge).astype(np.float32), dones, infos

    def _stop(
        self, stops: np.ndarray, obs: VecEnvObs, dones: np.ndarray, infos: list[dict[str, Any]]
    ) -> tuple[VecEnvObs, np.ndarray]:
        """End the episodes of the envs in ``stops`` as failures, and start their next ones."""
        dones = dones.copy()
        fresh = []
        for index in stops.tolist():
            first, _ = self.venv.env_method("reset", indices=[index])[0]
            infos[index]["terminal_observation"] = _take(obs, index)
            infos[index]["episode"] = {
                "r": float(self._return[index]),
                "l": int(self._length[index]),
                "t": 0.0,
            }
            obs = _put(obs, index, first)
            fresh.append(np.asarray(observation_image(first)))
            dones[index] = True
        signal = self.signal
        images = np.stack(fresh)
        signal.terminated[stops] = True
        assert signal.current_fear is not None
        signal.current_fear[stops] = score(signal.memory, images)
        if signal.observations is not None:
            signal.observations[stops] = images
        return obs, dones

    def action_masks(self) -> np.ndarray:
        """(n_envs, n_actions) allowed actions in the current views."""
        return self.kernel.masks(self.signal.current_fear, int(self.action_space.n))  # type: ignore[attr-defined]

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: int | Sequence[int] | None = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        if method_name == "action_masks":
            masks = self.action_masks()
            chosen = range(self.num_envs) if indices is None else np.atleast_1d(indices)
            return [masks[i] for i in chosen]
        return self.venv.env_method(method_name, *method_args, indices=indices, **method_kwargs)

    def has_attr(self, attr_name: str) -> bool:
        return attr_name == "action_masks" or self.venv.has_attr(attr_name)


class FearExperience(VecEnvWrapper):
    """Writes every env's failures into the memory its signal reads (:mod:`fir_memory.forms.experience`).

    The views acted from are the signal's current observations, so this wrapper
    scores nothing itself except after a write, when the current views are scored
    again so that a shield above acts on what the memory now knows.

    Args:
        venv: the vector environment.
        memory: a memory to learn into; None to use the :class:`FearSignal` below.
        settings: the :class:`~fir_memory.forms.experience.ExperienceSettings`.
        failure: decides whether an ending step failed (default: a hazard contact, or a
            termination with extrinsic reward <= 0).
        seed: seeds the reservoir.
    """

    def __init__(
        self,
        venv: VecEnv,
        memory: FearMemory | None = None,
        *,
        settings: ExperienceSettings | None = None,
        failure: FailurePredicate = default_failure,
        seed: int = 0,
    ) -> None:
        venv, self.signal = signal_below(venv, memory, FearSignal, "FearExperience")
        super().__init__(venv)
        self.kernel = ExperienceStep(
            self.signal.memory, self.num_envs, settings or ExperienceSettings(), failure, seed
        )
        self.recorder = self.kernel.recorder

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        acted = self.signal.observations
        if acted is None:
            raise NotResetError("FearExperience.step_wait was called before reset")
        obs, rewards, dones, infos = self.venv.step_wait()
        trials = np.array([info.get("shield_trial", False) for info in infos], dtype=bool)
        stops = np.array([info.get("shield_stop", False) for info in infos], dtype=bool)
        if self.kernel.record(acted, dones, self.signal.terminated, infos.__getitem__, trials, stops):
            self.signal.rescore()
        return obs, rewards, dones, infos


class FearLagrangian(VecEnvWrapper):
    """Subtracts ``lambda * info["cost"]`` from every reward; lambda follows dual ascent.

    See :mod:`fir_memory.forms.lagrangian`. ``info`` gains ``lagrangian_penalty``
    (also added to ``intrinsic_reward``) and ``lagrange_multiplier``.

    Args:
        venv: a vector env whose infos carry ``cost`` (e.g. envs wrapped in HazardMonitor).
        settings: the :class:`~fir_memory.forms.lagrangian.LagrangianSettings`.
        update_every: environment steps between updates of lambda (PPO: ``n_steps * n_envs``).
    """

    def __init__(
        self, venv: VecEnv, settings: LagrangianSettings | None = None, *, update_every: int
    ) -> None:
        super().__init__(venv)
        self.kernel = LagrangianPrice(settings or LagrangianSettings(), self.num_envs, update_every)

    @property
    def multiplier(self) -> float:
        return self.kernel.multiplier

    @property
    def history(self) -> list[tuple[int, float]]:
        return self.kernel.history

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        multiplier = self.kernel.multiplier
        costs = np.fromiter((info.get("cost", 0.0) for info in infos), float, self.num_envs)
        penalty = self.kernel.charge(costs, dones)
        for info in infos:
            info["lagrange_multiplier"] = multiplier
        add_intrinsic(infos, "lagrangian_penalty", penalty)
        return obs, (rewards + penalty).astype(np.float32), dones, infos


def _take(obs: VecEnvObs, index: int) -> object:
    """One env's observation out of a vector env's (array or dict of arrays)."""
    if isinstance(obs, dict):
        return {key: value[index].copy() for key, value in obs.items()}
    return np.asarray(obs)[index].copy()


def _put(obs: VecEnvObs, index: int, value: object) -> VecEnvObs:
    """Set one env's observation in a vector env's (in place; returns it)."""
    if isinstance(obs, dict):
        for key in obs:
            obs[key][index] = value[key]  # type: ignore[index]
        return obs
    obs[index] = value  # type: ignore[index]
    return obs
