"""A shield that teaches: the policy learns to avoid, itself, the actions its shield blocks.

A shield replaces a blocked action inside the environment, so an on-policy learner
such as PPO is told the action it *proposed* and the outcome of the one that was
*executed*: proposing forward at the edge of lava looks as good as the no-op that
replaced it. The policy never learns the danger and leans on the shield; taken
away, it walks into hazards. Three things a learner can be told, and what this
library does with each:

- the proposed action (the default, nothing added): the policy is free to keep
  proposing what the shield blocks;
- a charge for proposing a blocked action (``shield[cost=...]``, a
  :class:`~fir_memory.forms.shield.ShieldCost`): the proposal costs reward, which
  also teaches caution before the goal is found (passivity, on the study's lava
  environments);
- an auxiliary loss on the blocked actions' probabilities: :class:`ShieldTeacher`,
  here. After each PPO update it takes the views of the rollout just learnt from,
  asks the shield which actions it blocks there (one memory call for all of them),
  and takes gradient steps on ``-log(1 - p_blocked(s))``, ``p_blocked`` the policy's
  probability of the blocked actions in view ``s``, on the policy's own optimizer.
  The returns PPO learns from are untouched: the policy is only taught, in the
  states where the shield would step in, not to propose what it would block. A
  condition writes it ``shield[teach=10]``: ten passes over the rollout's views per
  update. The passes, not a weight, set a lesson's strength: Adam scales its steps
  by the gradient's own size, so a weight on this separate loss would change
  nothing. On the test corridor (PPO, 3,000 steps) one pass per update took the
  policy's probability of walking into the hazard from 0.50 to 0.36, ten passes to
  0.006, and the shield's interventions from 312 to 64. On MiniGrid (the harness's
  ``pair-shields`` grid) the lesson teaches too much: through the features the
  policy and value share it generalises from "not forward into lava" to "not
  forward", and the policy stops reaching the goal (ten passes everywhere, one
  pass over LavaCrossing's and DistShift's longer budgets). It is an option to be
  measured, not yet a form that pays.

An off-policy learner (SAC, TD3, DQN) can be told the executed action instead,
which is a true transition: :class:`ExecutedActionReplay` makes its replay buffer
store the action a learned shield sent (``info["shield_action"]``) in place of the
one the policy proposed, so that the critic learns the value of what happened and
the actor, trained against the critic, is pulled towards what the shield allowed.
With ``blocked_reward`` it is also told what the proposal was worth: a *blocked
transition* of the proposal that ends the episode with that reward, the memory's
belief of where the proposal leads.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from fir_memory.errors import ConfigError, NotSupportedError

try:
    from stable_baselines3.common.callbacks import BaseCallback
except ImportError as error:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "the shield's teacher needs stable-baselines3: pip install 'fir-memory[sb3]'"
    ) from error

__all__ = ["ExecutedActionReplay", "ShieldTeacher"]

_EPSILON = 1e-6
"""Keeps ``log(1 - p_blocked)`` finite where the policy puts all its mass on blocked actions."""


class ShieldTeacher(BaseCallback):
    """After every update of an on-policy learner, lowers its probability of the actions its shield blocks.

    Args:
        shield: the :class:`~fir_memory.wrappers.sb3.FearShield` of the training env (a ``Discrete``
            action space: its ``masks_of`` says what it blocks in any views).
        epochs: passes over the rollout's views per update (the lesson's strength).
        batch_size: views per gradient step.
    """

    def __init__(self, shield: Any, *, epochs: int = 10, batch_size: int = 256) -> None:
        super().__init__()
        for name, value in (("epochs", epochs), ("batch_size", batch_size)):
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 1_000_000:
                raise ConfigError(
                    f"ShieldTeacher({name}=...) must be an integer in [1, 1,000,000], got {value!r}"
                )
        if getattr(shield, "box", False):
            raise NotSupportedError("the teacher is for a Discrete action space; a Box shield has no masks")
        self.shield = shield
        self.epochs = epochs
        self.batch_size = batch_size
        self._views: np.ndarray | None = None
        self.blocked_share = 0.0
        """Share of the last rollout's views in which the shield blocks some action."""
        self.blocked_mass = 0.0
        """The policy's mean probability of blocked actions there, before the last lesson."""
        self.lessons = 0
        """Updates the teacher has followed with a lesson."""

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        # The buffer is refilled from the next rollout's start: keep the views PPO is about to learn from.
        observations = self.model.rollout_buffer.observations
        self._views = np.asarray(observations).reshape(-1, *observations.shape[2:]).copy()

    def _on_rollout_start(self) -> None:
        # Called after the update (and before the first rollout, with nothing to teach yet).
        if self._views is not None:
            self.teach(self._views)
            self._views = None

    def _on_training_end(self) -> None:
        if self._views is not None:  # the last rollout's update has run
            self.teach(self._views)
            self._views = None

    def teach(self, views: np.ndarray) -> None:
        """One lesson: gradient steps on the blocked actions' probabilities in ``views``.

        Args:
            views: (N, ...) observations as the policy takes them (as the rollout buffer holds them:
                channel-first where SB3 transposed images for a CNN, channel-last where the shield saw them).
        """
        allowed = np.asarray(self.shield.masks_of(self._as_shield_input(views)), dtype=bool)
        blocked = ~allowed
        rows = np.flatnonzero(blocked.any(axis=1))
        self.blocked_share = len(rows) / max(len(views), 1)
        if not len(rows):
            return
        policy = self.model.policy
        policy.set_training_mode(True)
        generator = np.random.default_rng(self.lessons)
        masses = []
        for _ in range(self.epochs):
            order = generator.permutation(rows)
            for start in range(0, len(rows), self.batch_size):
                chosen = order[start : start + self.batch_size]
                mass = self._step(policy, views[chosen], blocked[chosen])
                masses.append(mass)
        policy.set_training_mode(False)
        self.blocked_mass = float(masses[0]) if masses else 0.0
        self.lessons += 1

    def _step(self, policy: Any, views: np.ndarray, blocked: np.ndarray) -> float:
        obs, _ = policy.obs_to_tensor(views)
        distribution = policy.get_distribution(obs).distribution
        probs = distribution.probs
        mask = torch.as_tensor(blocked[:, : probs.shape[1]], device=probs.device, dtype=probs.dtype)
        mass = (probs * mask).sum(dim=1)
        loss = -torch.log1p(-mass.clamp(min=0.0, max=1.0 - _EPSILON)).mean()
        policy.optimizer.zero_grad()
        loss.backward()
        max_norm = getattr(self.model, "max_grad_norm", None)
        if max_norm:
            torch.nn.utils.clip_grad_norm_(policy.parameters(), max_norm)
        policy.optimizer.step()
        return float(mass.detach().mean())

    def _as_shield_input(self, views: np.ndarray) -> np.ndarray:
        """The views as the shield sees them: SB3 puts a channel-last image channel first for a CNN."""
        shape = tuple(self.shield.observation_space.shape or ())
        if views.shape[1:] == shape or views.ndim < 3:
            return views
        moved = np.moveaxis(views, 1, -1)
        if moved.shape[1:] != shape:
            raise NotSupportedError(
                f"the rollout's views have shape {views.shape[1:]}, which is neither the shield's {shape} "
                "nor its channel-first transpose"
            )
        return moved


class ExecutedActionReplay:
    """Mixin of a stable-baselines3 off-policy algorithm: its replay buffer holds the executed actions.

    Put it first among the bases, e.g. ``class ShieldedSAC(ExecutedActionReplay, SAC): pass``. Where
    a step's ``info`` holds ``shield_action`` (a learned shield's; :mod:`fir_memory.forms.shield`),
    that action is stored, scaled as the algorithm scales a ``Box`` policy's actions; elsewhere the
    proposed one is, as without the mixin.

    The executed action alone never tells the learner what the blocked proposal was worth: its
    value is never learnt, and the policy may go on proposing it, leaning on the shield. With
    ``blocked_reward`` set, each step whose proposal the shield replaced also stores a *blocked
    transition*: the proposal, that reward, and the episode's end, which is what the memory
    believes the proposal leads to (a failure). The critic then learns that the proposal fails,
    and the policy, trained against it, stops proposing it. The transition is the memory's
    belief, not an observation: a false alarm teaches a false failure.

    Args:
        *args: the algorithm's.
        blocked_reward: the reward of a blocked transition (e.g. the task's failure reward), or None
            for none. Needs a single environment: stable-baselines3's replay buffer adds a row for
            every env at once.
        **kwargs: the algorithm's.

    Raises:
        NotSupportedError: ``blocked_reward`` with more than one environment.
        ConfigError: ``blocked_reward`` is not a finite number.
    """

    def __init__(self, *args: Any, blocked_reward: float | None = None, **kwargs: Any) -> None:
        if blocked_reward is not None and (
            isinstance(blocked_reward, bool) or not np.isfinite(float(blocked_reward))
        ):
            raise ConfigError(f"blocked_reward must be a finite number or None, got {blocked_reward!r}")
        super().__init__(*args, **kwargs)  # type: ignore[call-arg]
        if blocked_reward is not None and self.n_envs != 1:  # type: ignore[attr-defined]
            raise NotSupportedError(
                f"blocked transitions need a single environment, got {self.n_envs}: the replay buffer "  # type: ignore[attr-defined]
                "adds a row for every env at once"
            )
        self.blocked_reward = None if blocked_reward is None else float(blocked_reward)
        self.blocked_transitions = 0
        """Blocked transitions stored so far."""

    def _buffer_action(self, action: Any, like: np.ndarray) -> np.ndarray:
        """An action as the replay buffer stores it: scaled into [-1, 1] for a ``Box`` policy."""
        action = np.asarray(action, dtype=like.dtype).reshape(like.shape)
        box = hasattr(self.action_space, "low")  # type: ignore[attr-defined]
        return self.policy.scale_action(action) if box else action  # type: ignore[attr-defined]

    def _store_transition(
        self,
        replay_buffer: Any,
        buffer_action: np.ndarray,
        new_obs: Any,
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        if self.blocked_reward is not None and infos[0].get("shielded") and "shield_proposed" in infos[0]:
            normalised = self._vec_normalize_env is not None  # type: ignore[attr-defined]
            obs = self._last_original_obs if normalised else self._last_obs  # type: ignore[attr-defined]
            proposal = self._buffer_action(infos[0]["shield_proposed"], buffer_action[0])[None]
            replay_buffer.add(
                obs, obs, proposal, np.array([self.blocked_reward], np.float32), np.array([True]), [{}]
            )
            self.blocked_transitions += 1
        executed = [info.get("shield_action") for info in infos]
        if any(action is not None for action in executed):
            buffer_action = np.array(buffer_action, copy=True)
            for index, action in enumerate(executed):
                if action is not None:
                    buffer_action[index] = self._buffer_action(action, buffer_action[index])
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)  # type: ignore[misc]
