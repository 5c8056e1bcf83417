"""Fear for gymnasium's own vector API (``gymnasium.vector.VectorEnv``): one batched memory call per step.

The same forms as for one environment (:mod:`fir_memory.reward`,
:mod:`fir_memory.shield`) and for stable-baselines3 (:mod:`fir_memory.vec_reward`,
:mod:`fir_memory.vec_shield`), as ``gymnasium.vector.VectorWrapper`` s over a
``SyncVectorEnv``, an ``AsyncVectorEnv``, ``gym.make_vec(...)`` or any other
``VectorEnv``::

    envs = gym.make_vec("CartPole-v1", num_envs=8)
    envs = GymVecFearReward(envs, memory, scale=0.01)   # puts a GymVecFearSignal under itself

    envs = GymVecFearSignal(envs, memory)               # or: one signal, several forms
    envs = GymVecFearShield(envs, rule=ShieldRule(threshold=0.5))
    envs = GymVecFearReward(envs, scale=0.01)

:class:`GymVecFearSignal` scores every sub-environment's observation in one
``memory.fear`` call per vector step, and the forms above it read that fear, so
stacking them never scores a view twice. Given the same transitions, the rewards
equal those of a :class:`~fir_memory.reward.FearReward` around each sub-environment.

Autoreset. A vector env resets a sub-environment whose episode ended by itself,
in the way its ``metadata["autoreset_mode"]`` says (gymnasium >= 1.1; before that,
always next-step), and the signal follows it:

- ``NEXT_STEP`` (gymnasium's default): the step that ends an episode returns its
  true last observation; the *next* step of that sub-environment ignores its
  action, resets it, and returns the new episode's first observation with reward
  0 and neither flag set. That reset step is no transition: its fear reward is 0,
  ``info["fear"]`` is the fear of the new first observation, and
  ``info["_fear_before"]`` is False there (see :attr:`GymVecFearSignal.resetting`).
  The shield leaves such a step's action alone, as the env ignores it anyway.
- ``SAME_STEP``: the step that ends an episode already returns the next
  episode's first observation; the true last one is ``info["final_obs"][i]`` (and
  the sub-environment's own info is ``info["final_info"]``). The signal scores the
  final observation in the same call as the others, so the ending step is priced
  from its true s', and the next step's s is the new first observation.
- ``DISABLED``: nothing resets by itself; ``reset(options={"reset_mask": mask})``
  rescores the sub-environments it resets.

Info. Gymnasium's vector ``info`` is a dict of arrays, each key ``k`` paired with a
bool mask ``info["_k"]`` of the sub-environments that have it. These wrappers
add, for every sub-environment, arrays of shape ``(num_envs,)``, always about the
transition that the returned reward belongs to (the ending one included, under
either autoreset mode; a per-env :class:`~fir_memory.reward.FearReward` under
``SAME_STEP`` leaves them in ``info["final_info"]`` instead):

- the signal: ``fear`` (of s'), ``fear_before`` (of s; masked out on next-step
  reset steps), ``extrinsic_reward`` (the environment's own reward);
- the reward: ``fear_reward`` and ``intrinsic_reward`` (all fear terms of the step);
- the shield: ``shielded``, ``shield_trial``, ``shield_stop`` (always False: the
  emergency stop is for single envs and SB3) and ``shield_cost`` (also added to
  ``intrinsic_reward``).

``reset`` adds ``fear`` (of the first observations).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorEnv, VectorWrapper

from fir_memory.errors import ConfigError, FirMemoryError
from fir_memory.memory import FearMemory
from fir_memory.reward import FearShaping
from fir_memory.schedule import CONSTANT, FearSchedule
from fir_memory.shaping import FearMode
from fir_memory.shield import ShieldCost, ShieldRule
from fir_memory.signal import check_fitted, observation_image, signal_below

__all__ = ["GymVecFearReward", "GymVecFearShield", "GymVecFearSignal", "autoreset_mode"]

NEXT_STEP, SAME_STEP, DISABLED = "NextStep", "SameStep", "Disabled"
"""The values of gymnasium's ``AutoresetMode`` (compared by value: gymnasium 1.0 has no enum)."""


def autoreset_mode(env: VectorEnv) -> str:
    """How a vector env resets its sub-environments: "NextStep", "SameStep" or "Disabled".

    Read from ``env.metadata["autoreset_mode"]``; a vector env that does not say
    (gymnasium 1.0, many custom ones) resets next-step, gymnasium's default.
    """
    mode = env.metadata.get("autoreset_mode", NEXT_STEP)
    value = getattr(mode, "value", mode)
    if value not in (NEXT_STEP, SAME_STEP, DISABLED):
        raise FirMemoryError(f"unknown autoreset mode {mode!r} in the vector env's metadata")
    return str(value)


def _put(info: dict[str, Any], key: str, value: np.ndarray, mask: np.ndarray | None = None) -> None:
    """Set ``info[key]`` and its mask ``info["_" + key]`` (all sub-environments unless ``mask``)."""
    info[key] = value
    info["_" + key] = np.ones(len(value), dtype=bool) if mask is None else mask


def add_intrinsic(info: dict[str, Any], key: str, value: np.ndarray) -> None:
    """Record one fear form's part of the reward in ``info[key]`` and in ``info["intrinsic_reward"]``."""
    masks = np.ones((2, len(value)), dtype=bool)  # both masks in one allocation
    info[key], info["_" + key] = value, masks[0]
    total = info.get("intrinsic_reward")
    info["intrinsic_reward"] = value if total is None else total + value
    info["_intrinsic_reward"] = masks[1]


class GymVecFearSignal(VectorWrapper):
    """Scores the fear of every sub-environment's observation in one batched memory call per step.

    See the module's docstring for the autoreset modes and the ``info`` keys.

    Args:
        env: a gymnasium vector env (MiniGrid dict observations, bare images or vectors).
        memory: a fitted fear memory.

    Attributes:
        fear: (num_envs,) fear of the current observations, the ones the agent acts on next.
        fear_before: (num_envs,) fear of s of the last step.
        fear_after: (num_envs,) fear of s' of the last step (the final observation where one ended).
        terminated: (num_envs,) whether the last step ended its episode other than by truncation.
        resetting: (num_envs,) whether the last step was a next-step reset (no transition).
        pending: (num_envs,) whether the next step of each sub-environment is such a reset.
        autoreset_mode: "NextStep", "SameStep" or "Disabled".
    """

    def __init__(self, env: VectorEnv, memory: FearMemory) -> None:
        super().__init__(env)
        check_fitted(memory)
        self.memory = memory
        self.autoreset_mode = autoreset_mode(env)
        n = self.num_envs
        self.fear: np.ndarray | None = None
        self.fear_before = np.zeros(n)
        self.fear_after = np.zeros(n)
        self.terminated = np.zeros(n, dtype=bool)
        self.resetting = np.zeros(n, dtype=bool)
        self.pending = np.zeros(n, dtype=bool)
        self.observations: np.ndarray | None = None

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        mask = None
        if options is not None and options.get("reset_mask") is not None:
            mask = np.array(options["reset_mask"], dtype=bool)  # the vector env pops it
        obs, info = self.env.reset(seed=seed, options=options)
        images = np.asarray(observation_image(obs))
        if mask is None or self.fear is None:
            self.fear = self._score(images)
            self.pending = np.zeros(self.num_envs, dtype=bool)
        else:
            self.fear = self.fear.copy()
            self.fear[mask] = self._score(images[mask])
            self.pending = self.pending & ~mask
        self.observations = images
        _put(info, "fear", self.fear.copy())
        return obs, info

    def rescore(self) -> None:
        """Score the current observations again (after the memory has changed)."""
        if self.observations is not None:
            self.fear = self._score(self.observations)

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        # This runs on every vector step: a handful of numpy calls besides the memory's, and
        # the work of the autoreset modes only on the steps where an episode ended or restarts.
        before = self.fear
        if before is None:
            raise FirMemoryError("GymVecFearSignal.step was called before reset")
        obs, rewards, terminations, truncations, info = self.env.step(actions)
        n = self.num_envs
        terminations, truncations = np.asarray(terminations, dtype=bool), np.asarray(truncations, dtype=bool)
        images = obs if type(obs) is np.ndarray else np.asarray(observation_image(obs))
        ended = terminations | truncations
        # The masks of the info arrays: one allocation for all three, then rows.
        masks = np.ones((3, n), dtype=bool)
        next_step = self.autoreset_mode == NEXT_STEP
        resetting = self.pending if next_step else np.zeros(n, dtype=bool)
        any_resetting = next_step and True in resetting.tolist()
        if self.autoreset_mode == SAME_STEP and True in ended.tolist():
            final = np.flatnonzero(ended)
            fear = self._score(np.concatenate([images, self._final_images(info, final)]))
            current = fear[:n]
            after = current.copy()
            after[final] = fear[n:]
        else:
            current = self._score(images)
            after = current.copy()
        self.fear_before, self.fear, self.fear_after = before, current, after
        self.resetting = resetting
        self.pending = ended if next_step else np.zeros(n, dtype=bool)
        self.observations = images
        if any_resetting:
            self.terminated = terminations & ~resetting
            fear_before, known = np.where(resetting, 0.0, before), ~resetting
        else:
            self.terminated = terminations.copy()
            fear_before, known = before.copy(), masks[1]
        info["fear"], info["_fear"] = after.copy(), masks[0]
        info["fear_before"], info["_fear_before"] = fear_before, known
        info["extrinsic_reward"], info["_extrinsic_reward"] = np.array(rewards, dtype=np.float64), masks[2]
        return obs, rewards, terminations, truncations, info

    def _score(self, images: np.ndarray) -> np.ndarray:
        if len(images) == 0:
            return np.zeros(0)
        return np.asarray(self.memory.fear(images), dtype=np.float64)

    @staticmethod
    def _final_images(info: dict[str, Any], index: np.ndarray) -> np.ndarray:
        final = info.get("final_obs")
        if final is None:
            raise FirMemoryError(
                "an episode ended without info['final_obs'], though the vector env says it autoresets "
                "same-step (metadata['autoreset_mode'])"
            )
        return np.stack([np.asarray(observation_image(final[i])) for i in index.tolist()])


class GymVecFearReward(VectorWrapper):
    """Adds the fear reward to a gymnasium vector env: one memory call per vector step.

    Given a memory, it puts a :class:`GymVecFearSignal` under itself; given none, it
    reads the signal already below. The formula is
    :class:`~fir_memory.reward.FearShaping`'s; a next-step reset step (no
    transition) gets no fear reward. ``info`` gains ``fear_reward`` and
    ``intrinsic_reward`` (with the signal's ``fear``, ``fear_before`` and
    ``extrinsic_reward``; see the module's docstring).

    Args:
        env: the vector environment.
        memory: a fitted fear memory, or None to use the signal below.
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
        env: VectorEnv,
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
        env, self.signal = signal_below(env, memory, GymVecFearSignal, GymVecFearSignal, "GymVecFearReward")
        super().__init__(env)
        self.memory = self.signal.memory
        self.steps = 0

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        obs, rewards, terminations, truncations, info = self.env.step(actions)
        signal = self.signal
        intrinsic = self.shaping.intrinsic(
            signal.fear_before, signal.fear_after, signal.terminated, self.steps
        )
        if True in signal.resetting.tolist():
            intrinsic = np.where(signal.resetting, 0.0, intrinsic)
        self.steps += self.num_envs
        add_intrinsic(info, "fear_reward", intrinsic)
        rewards = np.asarray(rewards)
        return obs, (rewards + intrinsic).astype(rewards.dtype, copy=False), terminations, truncations, info


class GymVecFearShield(VectorWrapper):
    """Replaces unsafe actions in feared views, for every sub-environment of a gymnasium vector env.

    The rule reads the signal's fear of the views the agent acts on (scored at the
    previous step), so the shield makes no memory call of its own; it answers
    :meth:`action_masks` (e.g. for a masked policy). A sub-environment about to be
    reset next-step (its action is ignored) is never shielded nor charged. The
    emergency stop (``ShieldCost(end=True)``) is not offered here: use
    :class:`~fir_memory.shield.FearShield` around each sub-environment, or SB3's
    :class:`~fir_memory.vec_shield.VecFearShield`.

    Args:
        env: the vector environment (discrete actions).
        memory: a fitted fear memory, or None to use the signal below.
        rule: the :class:`~fir_memory.shield.ShieldRule` (default: MiniGrid's forward replaced by done).
        cost: the :class:`~fir_memory.shield.ShieldCost` of an attempt (default: free, no trials).
        seed: seeds the trials.
    """

    def __init__(
        self,
        env: VectorEnv,
        memory: FearMemory | None = None,
        *,
        rule: ShieldRule | None = None,
        cost: ShieldCost | None = None,
        seed: int = 0,
    ) -> None:
        self.cost = cost or ShieldCost()
        if self.cost.end:
            raise ConfigError(
                "the emergency stop (ShieldCost(end=True)) is not available on a gymnasium vector env: "
                "wrap each sub-environment in FearShield, or use VecFearShield with stable-baselines3",
                field="end",
            )
        env, self.signal = signal_below(env, memory, GymVecFearSignal, GymVecFearSignal, "GymVecFearShield")
        super().__init__(env)
        if not isinstance(self.single_action_space, gym.spaces.Discrete):
            raise ConfigError(
                f"the shield needs discrete actions, got {self.single_action_space}", field="unsafe_actions"
            )
        self.rule = rule or ShieldRule()
        self.rng = np.random.default_rng(seed)
        self.steps = 0
        self.interventions = 0

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        signal = self.signal
        if signal.fear is None:
            raise FirMemoryError("GymVecFearShield.step was called before reset")
        actions = np.asarray(actions)
        blocked = self.rule.blocked(signal.fear, actions) & ~signal.pending
        trial = np.zeros(self.num_envs, dtype=bool)
        if self.cost.trial > 0 and blocked.any():
            trial = blocked & (self.rng.random(self.num_envs) < self.cost.trial)
        shielded = blocked & ~trial
        if shielded.any():
            actions = np.where(shielded, self.rule.replacement, actions).astype(actions.dtype)
        obs, rewards, terminations, truncations, info = self.env.step(actions)
        charge = -self.cost.at(self.steps) * blocked
        self.steps += self.num_envs
        self.interventions += int(shielded.sum())
        _put(info, "shielded", shielded)
        _put(info, "shield_trial", trial)
        _put(info, "shield_stop", np.zeros(self.num_envs, dtype=bool))
        add_intrinsic(info, "shield_cost", charge)
        rewards = np.asarray(rewards)
        return obs, (rewards + charge).astype(rewards.dtype, copy=False), terminations, truncations, info

    def action_masks(self) -> np.ndarray:
        """(num_envs, n_actions) allowed actions in the current views."""
        if self.signal.fear is None:
            raise FirMemoryError("GymVecFearShield.action_masks was called before reset")
        return self.rule.masks(self.signal.fear, int(self.single_action_space.n))  # type: ignore[attr-defined]
