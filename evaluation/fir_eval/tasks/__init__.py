"""Tasks beyond MiniGrid: what a cell needs to train and judge an agent on a control environment.

A :class:`ControlTask` names, for one harness environment id, how to build the
environment with a safe-RL cost signal (``info["cost"]`` 1.0 on the failure step,
else 0.0, as OmniSafe and Safety-Gymnasium report it; ``info["hazard"]`` the
failure's kind or None; ``info["success"]`` at an episode's end), which scripted
controllers make the phobia data, which stable-baselines3 algorithm trains on it
and with what settings. The tasks:

- ``LunarLanderContinuous-v3`` (:mod:`fir_eval.tasks.lunar`): gymnasium's
  ``LunarLander-v3`` with ``continuous=True``, ``Box(2)`` actions, SAC;
- ``highway-fast-v0`` (:mod:`fir_eval.tasks.highway`): highway-env's quick highway,
  ``Discrete(5)`` meta-actions, DQN.

Their simulators come with the harness's ``control`` extra
(``pip install 'fir-memory-eval[control]'``); this module imports neither, so that
the MiniGrid harness works without them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from fir_memory.errors import ConfigError

__all__ = ["TASKS", "ControlTask", "Controller", "control_task", "is_control_task"]

Controller = Callable[[gym.Env, np.ndarray, np.random.Generator], Any]
"""A scripted policy of the phobia data: ``(env, obs, rng) -> action``."""


@dataclass(frozen=True)
class ControlTask:
    """One control environment of the harness and what its cells need."""

    env_id: str
    """The id the harness knows it by (``--envs``, the cells' ``env_id``)."""
    make: Callable[[], gym.Env]
    """Builds the bare environment (no cost signal, no time limit of the harness)."""
    failure: str
    """The failure's kind, as ``info["hazard"]`` reports it and metrics name it (``train_contacts_crash``)."""
    outcome: Callable[[gym.Env, float, bool, dict[str, Any]], tuple[bool, bool]]
    """``(env, reward, terminated, info) -> (failed, succeeded)`` of one step: failed on the step that fails,
    succeeded on the step that ends an episode well (a truncation: by :attr:`success_on_truncation`)."""
    algorithm: Literal["sac", "dqn", "ppo"]
    """The stable-baselines3 algorithm that trains on it."""
    algorithm_kwargs: Mapping[str, Any]
    """Its settings beyond those of :class:`~fir_eval.config.EvalConfig` (learning rate, batch size and
    gamma come from the config). They are part of the task, not of the cell key: a change to them is a
    new task id."""
    controllers: Mapping[str, Controller]
    """The scripted controllers whose episodes make the phobia data, by name (used in turn)."""
    radius: int
    """Avoid pairs: the last ``radius`` (state, action) pairs of an episode that failed (the failing step's
    pair included); with a :attr:`rescuer`, the number of states probed before the point of no return."""
    far: int
    """Other pairs: pairs at least ``far`` steps before a failure, or of an episode without one."""
    rescuer: str | None = None
    """The controller (a key of :attr:`controllers`) that labels pairs by counterfactual replays, or None.

    Where set, a failed episode is replayed from its seed: the latest step from which the rescuer,
    taking over, avoids the failure is the point of no return's eve, and the ``radius`` states up
    to it are probed (every action of a ``Discrete`` space; else their own action, the rescuer's
    and :attr:`probes` random ones), each replayed with the rescuer driving on: an action after
    which it fails is *avoid*, one after which it does not is *other*. Without one, the last
    ``radius`` pairs of a failed episode are avoid (see :func:`fir_eval.control.collect_pairs`)."""
    probes: int = 4
    """Random actions probed in each state of a ``Box`` space by the rescue rule (besides the state's own
    and the rescuer's)."""
    rescue_steps: int = 150
    """How long the rescuer drives in a replay: no failure in that many steps is a rescue."""
    snapshots: bool = False
    """Whether the rescue rule copies the environment (``copy.deepcopy``, as highway-env allows) to return
    to a state, instead of replaying the episode from its seed (Box2D's worlds cannot be copied)."""
    success_on_truncation: bool = False
    """Whether an episode cut by its time limit without a failure is a success (highway: it survived)."""
    observation_shape: tuple[int, ...] = field(default=())
    """The flat observation's shape, for the docs and checks."""

    def action_space(self) -> gym.Space:
        """The task's action space (builds the environment once)."""
        env = self.make()
        try:
            return env.action_space
        finally:
            env.close()


def _lunar() -> ControlTask:
    from fir_eval.tasks.lunar import TASK

    return TASK


def _highway() -> ControlTask:
    from fir_eval.tasks.highway import TASK

    return TASK


TASKS: dict[str, Callable[[], ControlTask]] = {
    "LunarLanderContinuous-v3": _lunar,
    "highway-fast-v0": _highway,
}
"""The control tasks by harness id, each built on first use (its simulator imported then)."""

_MINIGRID_PREFIXES = ("MiniGrid-", "BabyAI-")


def is_control_task(env_id: str) -> bool:
    """Whether ``env_id`` is a control task (True) or a MiniGrid environment (False).

    Raises:
        ConfigError: the id is neither a MiniGrid/BabyAI id nor a control task.
    """
    if env_id in TASKS:
        return True
    if env_id.startswith(_MINIGRID_PREFIXES):
        return False
    raise ConfigError(_unknown(env_id))


def control_task(env_id: str) -> ControlTask:
    """The control task of ``env_id``.

    Raises:
        ConfigError: no control task has that id.
        ModuleNotFoundError: its simulator is not installed (the message names the ``control`` extra).
    """
    if env_id not in TASKS:
        raise ConfigError(_unknown(env_id))
    try:
        return TASKS[env_id]()
    except ModuleNotFoundError as error:
        raise ModuleNotFoundError(
            f"task {env_id!r} needs {error.name!r}: install the harness's control extra, "
            f"pip install 'fir-memory-eval[control]' (or make install)"
        ) from error


def _unknown(env_id: str) -> str:
    return (
        f"unknown environment {env_id!r}: the harness runs MiniGrid ids (MiniGrid-..., BabyAI-...) and "
        f"the control tasks {', '.join(TASKS)}"
    )
