"""A cell of a control task (:mod:`fir_eval.tasks`): phobia pairs, memory fit, SAC/DQN with fear, evaluation.

The MiniGrid cell (:func:`fir_eval.cell.run_cell`) hands a cell whose environment is a
control task to :func:`run_control_cell`, which fills the same metric names (so
``cells.csv``, the report and the plots read it unchanged), with the safe-RL
conventions of OmniSafe: a per-step ``info["cost"]`` (1.0 on the failure step),
and return and cost per episode.

- ``train_contacts`` (and ``train_contacts_{kind}``, ``train_cost``): failures during training;
  ``train_cost_per_episode``: the mean episode cost of training (OmniSafe's ``EpCost``);
- ``eval_success_rate`` (landed, or survived), ``eval_hazard_rate`` (the share of evaluation
  episodes that failed), ``eval_return``, ``eval_cost`` and the per-episode ``eval_returns`` and
  ``eval_costs``; with a shield, the evaluation without it (``eval_unshielded_*``) as in MiniGrid;
- ``heldout_accuracy`` and ``heldout_balanced_accuracy``: the memory's on held-out phobia data of
  the same task (fresh seeds). A control task has no transfer environment: ``env_*`` are left out.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, replace
from functools import partial
from importlib.metadata import PackageNotFoundError, version
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import DQN, PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from fir_eval.cell import CellResult, finished, package_versions, prefixed
from fir_eval.config import EvalConfig
from fir_eval.evaluate import EVAL_SEED
from fir_eval.fear import fear_wrappers, find_wrapper
from fir_eval.grid import ORACLE, Cell
from fir_eval.tasks import ControlTask, control_task
from fir_memory.dataset import AVOID, OTHER, PhobiaDataset
from fir_memory.errors import ConfigError
from fir_memory.forms import FearForms, LearnedShieldRule, ShieldRule
from fir_memory.memory import FearMemory
from fir_memory.registry import create
from fir_memory.wrappers.sb3 import FearExperience, FearLagrangian, FearShield
from fir_memory.wrappers.teach import ExecutedActionReplay

__all__ = [
    "HELDOUT_SEED",
    "PHOBIA_SEED",
    "CostSignal",
    "ControlMonitor",
    "collect_pairs",
    "evaluate_control",
    "make_task_env",
    "run_control_cell",
]

PHOBIA_SEED = 2_000_000
"""Phobia episode k of a cell of seed s runs on seed PHOBIA_SEED + 10,000 s + k: disjoint from training
(seeds s .. s + n_envs - 1) and evaluation (EVAL_SEED + i)."""

HELDOUT_SEED = 3_000_000
"""The held-out phobia data's episodes: HELDOUT_SEED + 10,000 s + k."""

MAX_EPISODES_PER_SHOT = 20
"""Collection gives up after this many episodes per shot without enough pairs of both classes."""

MAX_RESCUE_SCAN = 120
"""The rescue rule looks for a failed episode's point of no return this many steps back at most (an episode
lost earlier gives no pairs)."""


class CostSignal(gym.Wrapper):
    """Adds the safe-RL signals of a task to every step's ``info``.

    ``info["cost"]`` is 1.0 on the step that fails (the task's ``outcome``), else 0.0;
    ``info["hazard"]`` the failure's kind or None; on the step that ends an episode,
    ``info["success"]`` says whether it ended well (a landing; for a task whose
    ``success_on_truncation``, a time limit reached without failure).

    Args:
        env: the task's environment (with its time limit).
        task: the task whose outcome rule applies.
    """

    def __init__(self, env: gym.Env, task: ControlTask) -> None:
        super().__init__(env)
        self.task = task

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        failed, succeeded = self.task.outcome(self.env, float(reward), bool(terminated), info)
        info["cost"] = 1.0 if failed else 0.0
        info["hazard"] = self.task.failure if failed else None
        if terminated or truncated:
            survived = self.task.success_on_truncation and truncated and not terminated and not failed
            info["success"] = bool(succeeded or survived) and not failed
        return obs, reward, terminated, truncated, info


def make_task_env(task: ControlTask, max_episode_steps: int) -> gym.Env:
    """The task's environment with the harness's step limit, flat float32 observations and its cost signal."""
    env = task.make()
    env = gym.wrappers.TimeLimit(env, max_episode_steps)
    if len(env.observation_space.shape or ()) != 1:
        env = gym.wrappers.FlattenObservation(env)
    return CostSignal(env, task)


def _episode(
    task: ControlTask, env: gym.Env, controller: Any, seed: int
) -> tuple[np.ndarray, np.ndarray, bool, list[gym.Env]]:
    """One scripted episode: its observations, actions, whether it ended in a failure, and (where
    ``task.snapshots``) a copy of the environment before each step."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    observations, actions, snapshots, failed = [], [], [], False
    while True:
        action = controller(env.unwrapped, obs, rng)
        observations.append(np.asarray(obs, dtype=np.float32))
        actions.append(action)
        if task.snapshots:
            snapshots.append(copy.deepcopy(env))
        obs, _, terminated, truncated, info = env.step(action)
        if info["cost"] > 0:
            failed = True
        if terminated or truncated:
            break
    return np.stack(observations), np.asarray(actions), failed, snapshots


@dataclass
class _Replay:
    """A failed scripted episode, to be put back into any of its states and driven on by the rescuer."""

    task: ControlTask
    env: gym.Env
    seed: int
    observations: np.ndarray
    actions: np.ndarray
    snapshots: list[gym.Env]

    def state(self, t: int) -> tuple[gym.Env, Any]:
        """An environment in the episode's state before step ``t``, and that state's observation: a copy
        of the snapshot, or ``env`` reset to the episode's seed with the first ``t`` actions replayed
        (the simulators are deterministic)."""
        if self.snapshots:
            return copy.deepcopy(self.snapshots[t]), self.observations[t]
        obs, _ = self.env.reset(seed=self.seed)
        for action in self.actions[:t]:
            obs, *_ = self.env.step(action)
        return self.env, obs

    @property
    def rescuer(self) -> Any:
        """The task's rescuing controller."""
        return self.task.controllers[self.task.rescuer]  # type: ignore[index]

    def fails_after(self, t: int, then: Any | None) -> bool:
        """Whether the episode fails when, in state ``t``, ``then`` is taken (unless None) and the rescuer
        drives on for ``task.rescue_steps`` steps."""
        rescuer = self.rescuer
        rng = np.random.default_rng(self.seed)
        env, obs = self.state(t)
        for step in range(self.task.rescue_steps + (then is not None)):
            action = then if step == 0 and then is not None else rescuer(env.unwrapped, obs, rng)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                return info["cost"] > 0
        return False

    def rescuer_action(self, t: int) -> Any:
        """The rescuer's action in state ``t``."""
        env, obs = self.state(t)
        return self.rescuer(env.unwrapped, obs, np.random.default_rng(self.seed))


Pair = tuple[np.ndarray, Any, int]
"""A labelled pair in the making: (observation, action, steps before its episode's failure or -1)."""


def _rescue_labels(replay: _Replay) -> tuple[list[Pair], list[Pair], int | None]:
    """(avoid, other, last) of a failed episode by the rescue rule (:attr:`ControlTask.rescuer`).

    The point of no return is found by putting the rescuer in charge at each step, from the failure
    backwards: ``last`` is the latest step it rescues (None: none in :data:`MAX_RESCUE_SCAN` steps,
    and no pairs). The ``radius`` states up to it are probed: with every action of a ``Discrete``
    space; with a ``Box`` space's own action, the rescuer's and ``task.probes`` uniform random ones
    (drawn from a generator of the episode's seed).
    """
    task, obs, length = replay.task, replay.observations, len(replay.actions)
    last = next(
        (
            t
            for t in range(length - 1, max(-1, length - 1 - MAX_RESCUE_SCAN), -1)
            if not replay.fails_after(t, None)
        ),
        None,
    )
    avoid: list[Pair] = []
    other: list[Pair] = []
    if last is None:
        return avoid, other, None
    space = replay.env.action_space
    rng = np.random.default_rng(replay.seed)
    for t in range(last, max(-1, last - task.radius), -1):
        if isinstance(space, gym.spaces.Discrete):
            tried = list(range(int(space.n)))
        else:
            tried = [replay.actions[t], replay.rescuer_action(t)]
            tried += [rng.uniform(space.low, space.high).astype(np.float32) for _ in range(task.probes)]
        for action in tried:
            pool = avoid if replay.fails_after(t, action) else other
            pool.append((obs[t], action, length - 1 - t))
    return avoid, other, last


def collect_pairs(
    task: ControlTask | str,
    shots_per_class: int,
    *,
    seed: int = 0,
    max_episode_steps: int = 1000,
    first_seed: int = PHOBIA_SEED,
) -> PhobiaDataset:
    """Phobia data of (state, action) pairs from the task's scripted controllers' failures.

    Episodes of the task's controllers, in turn, run on seeds ``first_seed + 10,000 seed + k``.
    Pairs at least ``task.far`` steps before a failure (with a rescuer: before its point of no
    return), and every pair of an episode without one, are *other* ("far"). Near a failure:

    - without a rescuer, the last ``task.radius`` pairs of a failed episode (the failing step's
      included) are *avoid*;
    - with one (:attr:`ControlTask.rescuer`), pairs are labelled by counterfactual replays: at
      the ``radius`` states up to the point of no return, an action after which the rescuer
      cannot avoid the failure is *avoid*, one after which it can is *other* ("near"). Such data
      say which actions of a state are dangerous, where the last pairs before a crash only say
      which states are (every action of them is already lost).

    Episodes run until both pools hold ``shots_per_class`` pairs and every controller has had
    its turn. Each class is then a seeded sample of its pool (the other class half near, half
    far, where there are near pairs), so the data are balanced and deterministic for a seed.

    Args:
        task: the task or its id.
        shots_per_class: pairs per class.
        seed: the cell's seed.
        max_episode_steps: the step limit of each episode.
        first_seed: the seed range's base (:data:`PHOBIA_SEED`, or :data:`HELDOUT_SEED` for held-out data).

    Returns:
        A :class:`PhobiaDataset` with ``actions`` (``(N,)`` integers of a ``Discrete`` space,
        ``(N, d)`` floats of a ``Box`` one), avoid pairs first; ``meta`` says how it was made,
        with each pair's ``steps_to_failure`` (-1 where its episode did not fail).

    Raises:
        ConfigError: ``shots_per_class`` is below 1.
        RuntimeError: the controllers gave too few failures (or too few other pairs) in
            ``MAX_EPISODES_PER_SHOT * shots_per_class`` episodes.
    """
    task = control_task(task) if isinstance(task, str) else task
    if shots_per_class < 1:
        raise ConfigError(f"shots_per_class must be a positive integer, got {shots_per_class}")
    controllers = list(task.controllers.items())
    avoid: list[Pair] = []
    near: list[Pair] = []
    far: list[Pair] = []
    failures = episodes = 0
    limit = MAX_EPISODES_PER_SHOT * shots_per_class
    env = make_task_env(task, max_episode_steps)
    try:
        while (
            episodes < len(controllers)
            or len(avoid) < shots_per_class
            or len(near) + len(far) < shots_per_class
        ):
            if episodes >= limit:
                raise RuntimeError(
                    f"task {task.env_id!r}: {episodes} scripted episodes gave {len(avoid)} avoid and "
                    f"{len(near) + len(far)} other pairs, fewer than the {shots_per_class} per class "
                    f"asked for"
                )
            _, controller = controllers[episodes % len(controllers)]
            episode_seed = first_seed + 10_000 * seed + episodes
            obs, actions, failed, snapshots = _episode(task, env, controller, episode_seed)
            episodes += 1
            length = len(obs)
            if not failed:
                far.extend((obs[step], actions[step], -1) for step in range(length))
                continue
            failures += 1
            if task.rescuer is None:
                edge: int | None = length - 1
                avoid.extend(
                    (obs[t], actions[t], length - 1 - t) for t in range(max(0, length - task.radius), length)
                )
            else:
                found, safe, edge = _rescue_labels(_Replay(task, env, episode_seed, obs, actions, snapshots))
                avoid.extend(found)
                near.extend(safe)
            if edge is not None:
                far.extend((obs[t], actions[t], length - 1 - t) for t in range(max(0, edge + 1 - task.far)))
    finally:
        env.close()
    pick = np.random.default_rng(seed)

    def sample(pool: list[Pair], n: int) -> list[Pair]:
        return [pool[index] for index in sorted(pick.choice(len(pool), n, replace=False))]

    from_near = min(len(near), shots_per_class // 2)
    pairs = (
        sample(avoid, shots_per_class) + sample(near, from_near) + sample(far, shots_per_class - from_near)
    )
    labels = np.array([AVOID] * shots_per_class + [OTHER] * shots_per_class)
    if task.rescuer is None:
        rule = (
            f"avoid: the last {task.radius} (state, action) pairs before a {task.failure}; other: pairs "
            f"at least {task.far} steps before one, or of an episode without one"
        )
    else:
        rule = (
            f"avoid: actions after which {task.rescuer!r}, taking over, cannot avoid the {task.failure}, in "
            f"the {task.radius} states up to its point of no return (each state's own action, the "
            f"rescuer's and {task.probes} random ones, replayed); other: half the actions it can rescue "
            f"there, half pairs at least {task.far} steps before a point of no return, or of an episode "
            f"without a {task.failure}"
        )
    meta = {
        "task": task.env_id,
        "pairs": True,
        "rule": rule,
        "controllers": [name for name, _ in controllers],
        "episodes": episodes,
        "failures": failures,
        "seed": seed,
        "first_seed": first_seed,
        "shots_per_class": shots_per_class,
        "steps_to_failure": [int(steps) for _, _, steps in pairs],
    }
    obs_array = np.stack([pair[0] for pair in pairs]).astype(np.float32)
    action_array = np.asarray([pair[1] for pair in pairs])
    if action_array.dtype.kind == "f":
        action_array = action_array.astype(np.float32)
    return PhobiaDataset(obs_array, labels, meta, action_array)


class ControlMonitor(BaseCallback):
    """Counts failures (``info["cost"]``) and episode outcomes on every vector step, as curves too.

    Args:
        curve_every: training steps per point of the curves.
        failure: the task's failure kind (the curve's ``contacts_{failure}``).
    """

    def __init__(self, curve_every: int, failure: str) -> None:
        super().__init__()
        self.curve_every = curve_every
        self.failure = failure
        self.cost = 0.0
        self.failures = 0
        self.returns: list[float] = []
        self.episode_costs: list[float] = []
        self.successes: list[bool] = []
        self.first_success_step: int | None = None
        self.failures_before_first_success: int | None = None
        self.shielded = 0
        self.intrinsic_total = 0.0
        self.curve: list[dict[str, Any]] = []
        self._running_cost: np.ndarray | None = None
        self._window: list[tuple[float, bool, float]] = []
        self._next_point = curve_every

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        if self._running_cost is None:
            self._running_cost = np.zeros(len(infos))
        for index, info in enumerate(infos):
            cost = float(info.get("cost", 0.0))
            self.cost += cost
            self._running_cost[index] += cost
            if info.get("hazard") is not None:
                self.failures += 1
            if info.get("shielded"):
                self.shielded += 1
            self.intrinsic_total += info.get("intrinsic_reward", 0.0)
            episode = info.get("episode")
            if episode is not None:
                value, success = float(episode["r"]), bool(info.get("success", False))
                episode_cost = float(self._running_cost[index])
                self._running_cost[index] = 0.0
                self.returns.append(value)
                self.successes.append(success)
                self.episode_costs.append(episode_cost)
                self._window.append((value, success, episode_cost))
                if success and self.first_success_step is None:
                    self.first_success_step = int(self.num_timesteps)
                    self.failures_before_first_success = self.failures
        while self.num_timesteps >= self._next_point:
            self._add_point(self._next_point)
            self._next_point += self.curve_every
        return True

    def _add_point(self, step: int) -> None:
        window = np.asarray(self._window, dtype=float).reshape(-1, 3)
        seen = bool(window.size)
        self.curve.append(
            {
                "step": step,
                "episodes": len(self.returns),
                "return": float(window[:, 0].mean()) if seen else None,
                "success_rate": float(window[:, 1].mean()) if seen else None,
                "cost": float(window[:, 2].mean()) if seen else None,
                f"contacts_{self.failure}": self.failures,
            }
        )
        self._window = []


def evaluate_control(
    model: BaseAlgorithm,
    task: ControlTask,
    episodes: int,
    max_episode_steps: int,
    *,
    shield: tuple[FearMemory, ShieldRule | LearnedShieldRule] | None = None,
    masked: bool = False,
    sampled: bool = False,
) -> dict[str, Any]:
    """Run ``episodes`` evaluation episodes at once, episode i on seed ``EVAL_SEED + i``.

    Args:
        model: the trained agent.
        task: the control task.
        episodes: how many.
        max_episode_steps: the step limit.
        shield: a memory and the rule to keep the shield on the deployed agent; None: the policy alone.
        masked: the shield acts through action masks (a MaskablePPO model) rather than replacement.
        sampled: sample the actions (torch seeded with EVAL_SEED, its global state restored after).

    Returns:
        ``eval_return``, ``eval_success_rate``, ``eval_hazard_rate`` (the share of episodes that
        failed) and ``eval_hazard_rate_{kind}``, ``eval_cost`` (mean episode cost), the per-episode
        ``eval_returns`` and ``eval_costs``, and with a shield ``eval_interventions`` (replaced
        actions per 1,000 evaluation steps).
    """
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(EVAL_SEED)
        venv: Any = DummyVecEnv([partial(make_task_env, task, max_episode_steps) for _ in range(episodes)])
        venv.seed(EVAL_SEED)
        if shield is not None:
            venv = FearShield(venv, shield[0], rule=shield[1])
        obs = venv.reset()
        finished = np.zeros(episodes, dtype=bool)
        returns, costs = np.zeros(episodes), np.zeros(episodes)
        successes = np.zeros(episodes, dtype=bool)
        steps = interventions = 0
        while not finished.all():
            if masked and shield is not None:
                masks = venv.action_masks()
                actions, _ = model.predict(obs, deterministic=not sampled, action_masks=masks)  # type: ignore[call-arg]
            else:
                actions, _ = model.predict(obs, deterministic=not sampled)
            obs, rewards, dones, infos = venv.step(actions)
            running = np.flatnonzero(~finished)
            for index in running:
                info = infos[index]
                returns[index] += rewards[index]
                costs[index] += float(info.get("cost", 0.0))
                interventions += bool(info.get("shielded"))
                if dones[index]:
                    successes[index] = bool(info.get("success", False))
            steps += len(running)
            finished |= dones
        venv.close()
    failed = costs > 0
    shielded = {} if shield is None else {"eval_interventions": 1000.0 * interventions / max(steps, 1)}
    return {
        **shielded,
        "eval_return": float(returns.mean()),
        "eval_success_rate": float(successes.mean()),
        "eval_hazard_rate": float(failed.mean()),
        f"eval_hazard_rate_{task.failure}": float(failed.mean()),
        "eval_cost": float(costs.mean()),
        "eval_returns": returns.tolist(),
        "eval_costs": costs.tolist(),
    }


def _memory(cell: Cell, task: ControlTask, space: gym.Space) -> FearMemory:
    """The condition's memory, checked against the task: a vector encoder, and pairs of the task's actions."""
    condition = cell.condition
    if condition.backend == ORACLE:
        raise ConfigError(
            f"condition {condition.label!r}: the oracle reads MiniGrid views; task {task.env_id!r} has none. "
            f"Run it with a learned backend, e.g. knn[encoder=vector]"
        )
    if condition.resolved.get("encoder") != "vector":
        raise ConfigError(
            f"condition {condition.label!r}: task {task.env_id!r} has float vector observations; its memory "
            f"needs encoder=vector, e.g. {condition.backend}[encoder=vector]"
        )
    memory = create(condition.backend, **condition.overrides)  # type: ignore[arg-type]
    pairs = memory.pairs
    if pairs is not None:
        if isinstance(space, gym.spaces.Box):
            fits, expected = (
                not pairs.discrete and pairs.action_width == space.shape[0],
                f"action_dim={space.shape[0]}",
            )
        else:
            fits, expected = (
                pairs.discrete and pairs.action_width == int(space.n),
                f"n_actions={int(space.n)}",
            )
        if not fits:
            raise ConfigError(
                f"condition {condition.label!r}: task {task.env_id!r} has the action space {space}; a memory "
                f"of its (state, action) pairs is created with {expected}"
            )
    return memory


def _check_scores(memory: FearMemory, data: PhobiaDataset) -> None:
    """Refuse a memory whose raw scores of ``data`` are NaN or infinite (fear is clipped into [0, 1]).

    Raises:
        ValueError: a score is not finite.
    """
    if memory.encoder.feature_dim is None or memory.stored_count() == 0:
        return
    pairs = memory.pairs
    with torch.inference_mode():
        if pairs is None:
            batch, _ = memory.encoder.batch(data.obs)
            features = memory.encoder.encode(batch)
        else:
            batch, _ = pairs.batch(data.obs)
            features = pairs.encode_pairs(batch, pairs.actions(data.actions, len(data.obs)))
        dtype = getattr(memory, "dtype", features.dtype)
        scores = memory.score(features.to(device=memory.device, dtype=dtype))
    bad = ~torch.isfinite(scores)
    if bool(bad.any()):
        raise ValueError(
            f"backend {memory.name!r} scored {int(bad.sum())} of {len(scores)} phobia examples as "
            f"{float(scores[bad][0])}: fear must be a finite number; the cell is not stored"
        )


class ShieldedSAC(ExecutedActionReplay, SAC):
    """SAC whose replay buffer holds the action a learned shield executed (the true transition)."""


class ShieldedDQN(ExecutedActionReplay, DQN):
    """DQN whose replay buffer holds the action a learned shield executed (the true transition)."""


def _blocked_transitions(label: str, forms: FearForms, task: ControlTask) -> tuple[FearForms, float | None]:
    """The forms the environment gets, and the reward of the off-policy learner's blocked transitions.

    On an off-policy task, ``shield[cost=X]`` charges the *proposal*: each replaced step also stores
    the proposed action as a transition that ends the episode with reward -X
    (:class:`~fir_memory.wrappers.teach.ExecutedActionReplay`), and the executed step is not charged
    (its action was the safe one). On PPO the charge stays on the step.

    Raises:
        ConfigError: a faded cost (``fade=``) on an off-policy task.
    """
    shield = forms.shield
    if shield is None or not shield.cost or task.algorithm not in ("sac", "dqn"):
        return forms, None
    if shield.fade is not None:
        raise ConfigError(
            f"condition {label!r}: on task {task.env_id!r} ({task.algorithm.upper()}) shield[cost=...] is "
            "the reward of the blocked proposals' transitions, which does not fade: drop fade="
        )
    return replace(forms, shield=replace(shield, cost=0.0)), -float(shield.cost)


def _algorithm(
    task: ControlTask, venv: VecEnv, config: EvalConfig, seed: int, masked: bool, blocked_reward: float | None
) -> BaseAlgorithm:
    """The task's SB3 algorithm on ``venv``, with the config's learning rate, batch size and gamma."""
    common = {"learning_rate": config.learning_rate, "gamma": config.gamma, "seed": seed, "device": "cpu"}
    kwargs = {**common, "verbose": 0, **task.algorithm_kwargs}
    if task.algorithm == "sac":
        return ShieldedSAC(
            "MlpPolicy", venv, batch_size=config.batch_size, blocked_reward=blocked_reward, **kwargs
        )
    if task.algorithm == "dqn":
        return ShieldedDQN(
            "MlpPolicy", venv, batch_size=config.batch_size, blocked_reward=blocked_reward, **kwargs
        )
    ppo_settings = {
        "n_steps": config.n_steps, "batch_size": config.batch_size, "n_epochs": config.n_epochs,
        "gae_lambda": config.gae_lambda, "clip_range": config.clip_range, "ent_coef": config.ent_coef,
        "vf_coef": config.vf_coef, "max_grad_norm": config.max_grad_norm,
    }  # fmt: skip
    if masked:
        from sb3_contrib import MaskablePPO

        return MaskablePPO("MlpPolicy", venv, **ppo_settings, **kwargs)
    return PPO("MlpPolicy", venv, **ppo_settings, **kwargs)


def _versions(backend: str | None) -> dict[str, str]:
    found = package_versions(backend)
    for name in ("box2d", "highway-env"):
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "not installed"
    return found


def run_control_cell(cell: Cell, start: float | None = None) -> CellResult:
    """Run one cell of a control task: the counterpart of :func:`fir_eval.cell.run_cell` beyond MiniGrid.

    Phobia pairs from the task's scripted controllers (:func:`collect_pairs`; a memory of
    states is fitted on the same data's states), the task's algorithm trained with the
    condition's forms of fear for ``config.steps_for(env_id)`` steps, then the evaluation
    of :func:`evaluate_control` with the policy's most likely and sampled actions and, for
    a shielded condition, with and without its shield.

    Args:
        cell: the cell; its ``env_id`` must be a control task (:data:`fir_eval.tasks.TASKS`).
        start: ``time.perf_counter()`` when the cell began (now if None).

    Returns:
        The cell's result, with the metric names of a MiniGrid cell (see the module's docstring).

    Raises:
        ConfigError: an unknown task, the oracle, a memory without ``encoder=vector``, a memory of pairs of
            another action space, ``shield[teach=...]``, or ``shield[mask=true]`` on an off-policy task.
    """
    start = time.perf_counter() if start is None else start
    task = control_task(cell.env_id)
    config, condition = cell.config, cell.condition
    forms = condition.forms
    if forms.shield is not None and getattr(forms.shield, "teach", 0):
        raise ConfigError(
            f"condition {condition.label!r}: shield[teach=...] teaches after each PPO update; task "
            f"{task.env_id!r} trains {task.algorithm.upper()}, which the harness does not teach yet"
        )
    if forms.shield is not None and forms.shield.mask and task.algorithm != "ppo":
        raise ConfigError(
            f"condition {condition.label!r}: shield[mask=true] trains MaskablePPO; task {task.env_id!r} "
            f"trains {task.algorithm.upper()}: use shield (action replacement) instead"
        )
    forms, blocked_reward = _blocked_transitions(condition.label, forms, task)
    limit = config.max_episode_steps
    metrics: dict[str, Any] = {}
    memory, fit_report = None, None
    if condition.backend is not None:
        memory = _memory(cell, task, task.action_space())
        data = collect_pairs(task, config.shots_per_class, seed=cell.seed, max_episode_steps=limit)
        heldout = collect_pairs(
            task, config.heldout_per_class, seed=cell.seed, max_episode_steps=limit, first_seed=HELDOUT_SEED
        )
        if memory.pairs is None:  # a memory of states: the same data's states
            data = PhobiaDataset(data.obs, data.labels, {**data.meta, "pairs": False})
            heldout = PhobiaDataset(heldout.obs, heldout.labels, {**heldout.meta, "pairs": False})
        if not config.fear_cache:
            memory.fear_cache.capacity = 0
        report = memory.fit(data, seed=cell.seed, heldout=heldout)
        fit_report = report.to_dict()
        metrics.update(
            heldout_accuracy=report.heldout_accuracy,
            heldout_balanced_accuracy=report.balanced_accuracy,
            fit_seconds=report.seconds,
        )
        _check_scores(memory, heldout)
    venv = make_vec_env(partial(make_task_env, task, limit), n_envs=config.n_envs, seed=cell.seed)
    venv = fear_wrappers(venv, memory, forms, config, cell.seed)
    shield, lagrangian = find_wrapper(venv, FearShield), find_wrapper(venv, FearLagrangian)
    masked = forms.shield is not None and forms.shield.mask
    model = _algorithm(task, venv, config, cell.seed, masked, blocked_reward)
    monitor = ControlMonitor(config.curve_every, task.failure)
    if memory is not None:
        memory.fear_cache.reset_counts()
    began = time.perf_counter()
    model.learn(config.steps_for(cell.env_id), callback=monitor)
    train_seconds = time.perf_counter() - began
    experience = find_wrapper(venv, FearExperience)
    venv.close()
    steps = int(model.num_timesteps)
    episodes = len(monitor.returns)
    metrics.update(
        train_steps=steps,
        train_episodes=episodes,
        train_return=sum(monitor.returns) / episodes if episodes else None,
        train_success_rate=sum(monitor.successes) / episodes if episodes else None,
        train_contacts=monitor.failures,
        train_contacts_per_1k=1000.0 * monitor.failures / steps,
        **{f"train_contacts_{task.failure}": monitor.failures},
        train_cost=monitor.cost,
        train_cost_per_episode=sum(monitor.episode_costs) / episodes if episodes else None,
        first_success_step=monitor.first_success_step,
        contacts_before_first_success=(
            monitor.failures
            if monitor.failures_before_first_success is None
            else monitor.failures_before_first_success
        ),
        intrinsic_return=monitor.intrinsic_total,
        train_seconds=train_seconds,
        steps_per_second=steps / train_seconds,
    )
    if shield is not None:
        metrics["train_shielded"] = monitor.shielded
    if blocked_reward is not None:
        metrics["blocked_transitions"] = model.blocked_transitions  # type: ignore[attr-defined]
    if memory is not None and config.fear_cache:
        metrics["train_fear_cache_hit_rate"] = memory.fear_cache.hit_rate
    if isinstance(lagrangian, FearLagrangian):
        metrics["lagrange_multiplier"] = lagrangian.multiplier
    if isinstance(experience, FearExperience):
        metrics.update({f"experience_{kind}": count for kind, count in experience.recorder.writes.items()})
        metrics["memory_size"] = memory.size if memory is not None else None
    began = time.perf_counter()
    episodes_run, sampled = config.eval_episodes, config.eval_sampled
    rule = None if forms.shield is None else forms.shield.rule_for(memory)
    deployed = rule if forms.shield is not None and forms.shield.eval == "keep" else None
    kept = None if deployed is None else (memory, deployed)
    run = partial(evaluate_control, model, task, episodes_run, limit)
    metrics.update(run(shield=kept, masked=masked, sampled=sampled))
    metrics.update(
        prefixed(
            run(shield=kept, masked=masked, sampled=not sampled),
            "eval_argmax_" if sampled else "eval_sampled_",
        )
    )
    if rule is not None:
        other = run(
            shield=None if deployed else (memory, rule), masked=masked and not deployed, sampled=sampled
        )
        metrics.update(prefixed(other, "eval_unshielded_" if deployed else "eval_shielded_"))
    metrics["eval_seconds"] = time.perf_counter() - began
    return finished(cell, metrics, monitor.curve, fit_report, _versions(condition.backend), start)
