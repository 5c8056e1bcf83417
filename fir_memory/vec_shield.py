"""Fear as a shield for stable-baselines3 vector environments (needs the ``sb3`` extra)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from fir_memory.errors import NotResetError
from fir_memory.memory import FearMemory
from fir_memory.shield import ShieldCost, ShieldRule
from fir_memory.signal import observation_image, signal_below
from fir_memory.vec_signal import VecEnv, VecEnvObs, VecEnvStepReturn, VecEnvWrapper, VecFearSignal


class VecFearShield(VecEnvWrapper):
    """Replaces unsafe actions in feared views, for every env of a vector env at once.

    The rule reads the signal's fear of the views the agent acts on, computed at
    the previous step, so the shield costs no memory call of its own. It also
    answers ``env_method("action_masks")``, which is how sb3-contrib's MaskablePPO
    asks for masks: with it, the agent never samples an unsafe action in a feared
    view, rather than having it replaced. ``info`` gains ``shielded``,
    ``shield_trial``, ``shield_stop`` and ``shield_cost`` (also added to
    ``intrinsic_reward``).

    With ``cost.end`` a blocked env takes the replacement (a no-op) and is then
    reset here: its step reports ``done``, ``info["terminal_observation"]`` the
    blocked view, and ``info["episode"]`` its extrinsic return and length (the
    ``Monitor`` inside never saw the episode end); the signal below is told, so
    that a reward above prices the stop as a termination from the feared view.

    Args:
        venv: the vector environment.
        memory: a fitted fear memory, or None to use the signal below.
        rule: the :class:`~fir_memory.shield.ShieldRule` (default: MiniGrid's forward replaced by done).
        cost: the :class:`~fir_memory.shield.ShieldCost` of an attempt (default: free, no trials).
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
        venv, self.signal = signal_below(venv, memory, VecFearSignal, VecFearSignal, "VecFearShield")
        super().__init__(venv)
        self.rule = rule or ShieldRule()
        self.cost = cost or ShieldCost()
        self.rng = np.random.default_rng(seed)
        self.steps = 0
        self.interventions = 0
        self._blocked = np.zeros(self.num_envs, dtype=bool)
        self._trial = np.zeros(self.num_envs, dtype=bool)
        self._return = np.zeros(self.num_envs)
        self._length = np.zeros(self.num_envs, dtype=np.int64)

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        if self.signal.fear is None:
            raise NotResetError("VecFearShield.step was called before reset")
        replaced, blocked = self.rule.apply(self.signal.fear, actions)
        trial = np.zeros(self.num_envs, dtype=bool)
        if self.cost.trial > 0 and blocked.any():
            trial = blocked & (self.rng.random(self.num_envs) < self.cost.trial)
            replaced[trial] = np.asarray(actions)[trial]
        self._blocked, self._trial = blocked, trial
        self.venv.step_async(replaced)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        charge = -self.cost.at(self.steps) * self._blocked
        self.steps += self.num_envs
        shielded = self._blocked & ~self._trial
        shielded_list = shielded.tolist()  # for the infos; its count costs less than a numpy sum
        self.interventions += shielded_list.count(True)
        if self.cost.end:  # the episode's return and length, which a stop reports itself
            self._return += [
                info.get("extrinsic_reward", r) for info, r in zip(infos, rewards.tolist(), strict=True)
            ]
            self._length += 1
        if self.cost.end and True in shielded_list:
            # A stop that falls on the time limit's last step still ends the episode as a failure,
            # as the hazard would have: no bootstrapping from the blocked view.
            for index in np.flatnonzero(shielded & dones):
                infos[index]["TimeLimit.truncated"] = False
                infos[index]["shield_stop"] = True
                self.signal.terminated[index] = True
            if (shielded & ~dones).any():
                obs, dones = self._stop(np.flatnonzero(shielded & ~dones), obs, dones, infos)
        flags = zip(infos, shielded_list, self._trial.tolist(), charge.tolist(), strict=True)
        for info, s, t, c in flags:
            info["shielded"], info["shield_trial"], info["shield_cost"] = s, t, c
            info.setdefault("shield_stop", False)
            info["intrinsic_reward"] = info.get("intrinsic_reward", 0.0) + c
        if self.cost.end:
            self._return[dones] = 0.0
            self._length[dones] = 0
        return obs, (rewards + charge).astype(np.float32), dones, infos

    def _stop(
        self, stops: np.ndarray, obs: VecEnvObs, dones: np.ndarray, infos: list[dict[str, Any]]
    ) -> tuple[VecEnvObs, np.ndarray]:
        """End the episodes of the envs in ``stops`` as failures, and start their next ones."""
        dones = dones.copy()
        fresh = []
        for index in stops.tolist():
            first, _ = self.venv.env_method("reset", indices=[index])[0]
            infos[index]["terminal_observation"] = _take(obs, index)
            infos[index]["shield_stop"] = True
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
        signal.fear[stops] = np.asarray(signal.memory.fear(images), dtype=np.float64)
        if signal.observations is not None:
            signal.observations[stops] = images
        return obs, dones

    def action_masks(self) -> np.ndarray:
        """(n_envs, n_actions) allowed actions in the current views."""
        if self.signal.fear is None:
            raise NotResetError("VecFearShield.action_masks was called before reset")
        return self.rule.masks(self.signal.fear, int(self.action_space.n))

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
