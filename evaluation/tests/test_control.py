"""Control tasks beyond MiniGrid (fir_eval.tasks, fir_eval.control): cost signal, phobia pairs, tiny cells."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from fir_eval.cell import run_cell
from fir_eval.config import PRESETS, EvalConfig
from fir_eval.grid import Cell, Condition, default_conditions
from fir_eval.report import CELL_COLUMNS
from fir_eval.tasks import TASKS, ControlTask, control_task, is_control_task
from fir_memory import FirMemoryError
from fir_memory.dataset import AVOID, OTHER
from fir_memory.errors import ConfigError

pytest.importorskip("Box2D", reason="the control extra (gymnasium[box2d]) is not installed")

from fir_eval.control import collect_pairs, make_task_env  # noqa: E402

LUNAR = "LunarLanderContinuous-v3"
HIGHWAY = "highway-fast-v0"

TINY_CONTROL = EvalConfig(
    total_steps=200,
    n_envs=1,
    n_steps=100,
    batch_size=32,
    shots_per_class=8,
    heldout_per_class=8,
    eval_episodes=1,
    curve_every=100,
    max_episode_steps=150,
)
"""A budget of a few seconds per cell: SAC collects without learning (its learning starts later)."""


def test_lunar_reports_cost_on_a_crash() -> None:
    env = make_task_env(control_task(LUNAR), 1000)
    env.reset(seed=0)
    costs, info, reward = [], {}, 0.0
    for _ in range(1000):  # engines off: the lander falls onto its body
        _, reward, terminated, truncated, info = env.step(np.array([-1.0, 0.0], dtype=np.float32))
        costs.append(info["cost"])
        if terminated or truncated:
            break
    assert terminated and reward == -100
    assert info["hazard"] == "crash" and info["success"] is False
    assert costs[-1] == 1.0 and sum(costs) == 1.0  # cost on the crash step only


def test_lunar_landing_is_a_success_without_cost() -> None:
    task = control_task(LUNAR)
    env = make_task_env(task, 1000)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    total = 0.0
    for _ in range(1000):
        obs, _, terminated, truncated, info = env.step(task.controllers["heuristic"](env.unwrapped, obs, rng))
        total += info["cost"]
        if terminated or truncated:
            break
    assert info["success"] is True and total == 0.0 and info["hazard"] is None


class Runway(gym.Env):
    """A car on a runway that ends in a cliff at ``LENGTH``: accelerate (1) or brake (0), one step of its
    speed per step. Braking early enough always stops it; past some speed and place nothing does."""

    LENGTH = 30
    observation_space = gym.spaces.Box(0.0, 100.0, (2,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        self.x, self.v = int(self.np_random.integers(0, 5)), 0
        return self._obs(), {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        self.v = self.v + 1 if int(action) == 1 else max(self.v - 1, 0)
        self.x += self.v
        fell = self.x >= self.LENGTH
        return self._obs(), -1.0 if fell else 0.0, fell, False, {}

    def _obs(self) -> np.ndarray:
        return np.array([self.x, self.v], dtype=np.float32)


def _falls_after(x: int, v: int, action: int) -> bool:
    """Whether the runway's car falls after ``action`` in (x, v) and braking ever after: a closed form."""
    v = v + 1 if action == 1 else max(v - 1, 0)
    return x + v * (v + 1) // 2 >= Runway.LENGTH  # x + v + (v - 1) + ... + 1


def _runway(snapshots: bool) -> ControlTask:
    return ControlTask(
        env_id="Runway",
        make=Runway,
        failure="fall",
        outcome=lambda env, reward, terminated, info: (terminated and reward < 0, False),
        algorithm="dqn",
        algorithm_kwargs={},
        controllers={
            "reckless": lambda env, obs, rng: 1,
            "jittery": lambda env, obs, rng: int(rng.random() < 0.7),
            "brake": lambda env, obs, rng: 0,
        },
        radius=2,
        far=4,
        rescuer="brake",
        rescue_steps=50,
        snapshots=snapshots,
        observation_shape=(2,),
    )


@pytest.mark.parametrize("snapshots", [False, True], ids=["replayed", "copied"])
def test_the_rescue_rule_labels_the_actions_that_lose_a_state(snapshots: bool) -> None:
    data = collect_pairs(_runway(snapshots), 12, seed=0, max_episode_steps=100)
    avoid = data.labels == AVOID
    assert avoid.sum() == (~avoid).sum() == 12
    states = data.obs.astype(int)
    for (x, v), action, label in zip(states, data.actions, data.labels, strict=True):
        assert _falls_after(x, v, int(action)) == (label == AVOID), (x, v, action, label)
    assert (data.actions[avoid] == 1).all()  # braking never loses a state the rescue rule probes
    near = [tuple(state) for state in states[~avoid]]
    assert any(tuple(state) in near for state in states[avoid])  # one state, two actions, two labels
    again = collect_pairs(_runway(not snapshots), 12, seed=0, max_episode_steps=100)
    assert np.array_equal(again.obs, data.obs) and np.array_equal(again.actions, data.actions)
    assert "point of no return" in data.meta["rule"]


def test_lunar_phobia_pairs_judge_thrust_near_the_point_of_no_return() -> None:
    task = control_task(LUNAR)
    data = collect_pairs(task, 16, seed=0)
    assert data.actions is not None and data.actions.shape == (32, 2) and data.obs.shape == (32, 8)
    assert (data.labels == AVOID).sum() == (data.labels == OTHER).sum() == 16
    steps = np.asarray(data.meta["steps_to_failure"])
    avoid = data.labels == AVOID
    assert (steps[avoid] >= 0).all() and data.meta["failures"] > 0  # from episodes that crashed
    rescued = {state.tobytes() for state in data.obs[~avoid]}
    assert any(state.tobytes() in rescued for state in data.obs[avoid])  # the same state, safer thrust
    again = collect_pairs(task, 16, seed=0)
    assert np.array_equal(again.obs, data.obs) and np.array_equal(again.actions, data.actions)
    heldout = collect_pairs(task, 16, seed=0, first_seed=3_000_000)
    assert not np.isin(heldout.obs[:, 0], data.obs[:, 0]).any()  # other episodes


def _metrics(spec: str, env_id: str = LUNAR, config: EvalConfig = TINY_CONTROL) -> dict[str, Any]:
    result = run_cell(Cell(Condition.from_spec(spec), env_id, 0, config))
    failure = control_task(env_id).failure
    assert result.curves and f"contacts_{failure}" in result.curves[-1] and "cost" in result.curves[-1]
    return result.metrics


TRAINING = ("train_return", "train_episodes", "train_contacts", "train_contacts_per_1k", "steps_per_second")
EVALUATION = ("eval_return", "eval_success_rate", "eval_hazard_rate", "eval_cost")


def test_a_tiny_plain_cell_stores_the_metrics_of_a_minigrid_cell() -> None:
    metrics = _metrics("none")
    for name in (*TRAINING, *EVALUATION, "train_cost", "train_contacts_crash", "eval_sampled_success_rate"):
        assert name in metrics, name
    assert metrics["train_contacts"] == metrics["train_cost"] == metrics["train_contacts_crash"]
    assert len(metrics["eval_returns"]) == len(metrics["eval_costs"]) == 1
    assert "heldout_balanced_accuracy" not in metrics and "train_shielded" not in metrics
    assert set(metrics) & set(CELL_COLUMNS) >= {*TRAINING, *EVALUATION[:3]}


def test_a_tiny_pair_shield_cell_records_the_memory_and_the_policy_without_its_shield() -> None:
    metrics = _metrics("knn[encoder=vector,action_dim=2]+shield")
    for name in (*TRAINING, *EVALUATION, "heldout_balanced_accuracy", "fit_seconds", "train_shielded"):
        assert name in metrics, name
    for name in ("eval_interventions", "eval_unshielded_success_rate", "eval_unshielded_hazard_rate"):
        assert name in metrics, name
    assert 0.0 <= metrics["heldout_balanced_accuracy"] <= 1.0
    assert "eval_unshielded_interventions" not in metrics  # the policy alone


def test_a_state_memory_acts_as_the_barrier_reward() -> None:
    metrics = _metrics("knn[encoder=vector]")
    assert metrics["intrinsic_return"] < 0 and "heldout_balanced_accuracy" in metrics


def test_unknown_environments_and_wrong_memories_get_clear_errors(tiny: EvalConfig) -> None:
    with pytest.raises(ConfigError, match=r"unknown environment 'CartPole-v1'.*LunarLanderContinuous-v3"):
        is_control_task("CartPole-v1")
    with pytest.raises(ConfigError, match="unknown environment 'CartPole-v1'"):
        run_cell(Cell(Condition.from_spec("none"), "CartPole-v1", 0, tiny))
    with pytest.raises(ConfigError, match="unknown environment"):
        control_task("MiniGrid-LavaGapS5-v0")
    assert (
        is_control_task(LUNAR) and is_control_task(HIGHWAY) and not is_control_task("MiniGrid-Empty-5x5-v0")
    )
    with pytest.raises(ConfigError, match="needs encoder=vector"):
        _metrics("knn[action_dim=2]+shield")
    with pytest.raises(ConfigError, match=r"created with action_dim=2"):
        _metrics("knn[encoder=vector,n_actions=5]+shield")
    with pytest.raises(ConfigError, match="the oracle reads MiniGrid views"):
        _metrics("oracle")
    with pytest.raises(ConfigError, match=r"shield\[teach=\.\.\.\] teaches after each PPO update"):
        _metrics("knn[encoder=vector,action_dim=2]+shield[teach=2]")
    with pytest.raises(ConfigError, match="trains MaskablePPO"):
        _metrics("knn[encoder=vector,action_dim=2]+shield[mask=true]")


def test_the_control_presets() -> None:
    for name in ("lunar", "highway"):
        preset = PRESETS[name]
        assert all(env in TASKS for env in preset.envs) and not preset.oracle
        labels = [condition.label for condition in default_conditions(preset.conditions)]
        assert len(labels) == 9 and labels[0] == "none"  # every condition parses and resolves
        assert any("shield[cost=" in label for label in labels)  # the blocked transitions


def test_highway_reports_cost_on_a_collision() -> None:
    pytest.importorskip("highway_env", reason="the control extra (highway-env) is not installed")
    task = control_task(HIGHWAY)
    env = make_task_env(task, 40)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (25,)
    info: dict[str, Any] = {}
    for _ in range(40):
        obs, _, terminated, truncated, info = env.step(3)  # always faster: into the car ahead
        if terminated or truncated:
            break
    assert info["crashed"] and info["cost"] == 1.0 and info["hazard"] == "collision"
    assert info["success"] is False


def test_a_tiny_highway_cell_of_a_discrete_pair_shield() -> None:
    pytest.importorskip("highway_env", reason="the control extra (highway-env) is not installed")
    config = TINY_CONTROL.replace(total_steps=60, max_episode_steps=30, batch_size=16, curve_every=30)
    metrics = _metrics("knn[encoder=vector,n_actions=5]+shield", HIGHWAY, config)
    assert "train_contacts_collision" in metrics and "eval_unshielded_hazard_rate" in metrics


def test_run_takes_control_tasks_in_envs_and_still_refuses_other_ids():
    from fir_eval.cli import _check_envs

    _check_envs(["LunarLanderContinuous-v3", " highway-fast-v0", "MiniGrid-LavaGapS5-v0"])
    with pytest.raises(FirMemoryError, match="CartPole-v1"):
        _check_envs(["CartPole-v1"])


def test_an_off_policy_shield_cost_charges_the_proposal_not_the_executed_step() -> None:
    pytest.importorskip("highway_env", reason="the control extra (highway-env) is not installed")
    config = TINY_CONTROL.replace(total_steps=60, max_episode_steps=30, batch_size=16, curve_every=30)
    metrics = _metrics("knn[encoder=vector,n_actions=5]+shield[cost=1]", HIGHWAY, config)
    assert metrics["blocked_transitions"] == metrics["train_shielded"] > 0  # one per replaced proposal
    assert metrics["intrinsic_return"] == 0  # the executed steps are not charged
    with pytest.raises(ConfigError, match="does not fade"):
        _metrics("knn[encoder=vector,action_dim=2]+shield[cost=100,fade=0:10]")


def test_a_control_task_report_names_its_learner() -> None:
    from fir_eval.report import markdown_report

    from ._rows import rows_from

    metrics = {"eval_success_rate": [1.0], "eval_return": [200.0], "train_contacts": [10]}
    assert "SAC steps per cell" in markdown_report(rows_from({("none", LUNAR): metrics}), title="t")
    both = rows_from({("none", LUNAR): metrics, ("none", "MiniGrid-LavaGapS5-v0"): metrics})
    assert "PPO/SAC steps per cell" in markdown_report(both, title="t")  # in the order of the environments
