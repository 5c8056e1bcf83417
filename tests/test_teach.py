"""The shield that teaches: ShieldTeacher lowers the policy's probability of what its shield blocks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fir_memory import ConfigError, NotSupportedError
from fir_memory.forms import parse
from fir_memory.testing.wrappers import BoxCorridor, Corridor, corridor_box_memory, corridor_pair_memory

sb3 = pytest.importorskip("stable_baselines3")
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from fir_memory.wrappers.sb3 import FearShield  # noqa: E402
from fir_memory.wrappers.teach import ShieldTeacher  # noqa: E402

FORWARD = 1  # the corridor's step towards the hazard, which the memory fears from cell 3


def trained(epochs: int | None, steps: int = 3000) -> tuple[np.ndarray, int, ShieldTeacher | None]:
    """PPO on the shielded corridor: its probability of forward per cell, the interventions, the teacher."""
    torch.set_num_threads(1)
    venv = FearShield(DummyVecEnv([Corridor] * 4), corridor_pair_memory())
    model = sb3.PPO("MlpPolicy", venv, n_steps=64, batch_size=64, seed=0, device="cpu", verbose=0)
    teacher = None if epochs is None else ShieldTeacher(venv, epochs=epochs)
    model.learn(steps, callback=teacher)
    with torch.no_grad():
        probs = model.policy.get_distribution(torch.eye(5)).distribution.probs.numpy()
    return probs[:, FORWARD], venv.interventions, teacher


def test_the_lesson_teaches_the_policy_not_to_propose_what_the_shield_blocks():
    leaning, leaning_interventions, _ = trained(None)
    taught, taught_interventions, teacher = trained(10)
    assert leaning[3] > 0.3  # without a lesson the policy keeps proposing the blocked step
    assert taught[3] < 0.05 and taught_interventions < leaning_interventions / 2
    assert taught[:3].min() > 0.8  # forward is still what pays before cell 3
    assert teacher is not None and teacher.lessons >= 10 and 0 < teacher.blocked_share < 1


def test_the_same_seed_gives_the_same_lesson():
    first, _, _ = trained(2, steps=512)
    again, _, _ = trained(2, steps=512)
    np.testing.assert_array_equal(first, again)


def test_what_the_teacher_cannot_teach_is_refused():
    box = FearShield(DummyVecEnv([BoxCorridor]), corridor_box_memory())
    with pytest.raises(NotSupportedError, match="Discrete"):
        ShieldTeacher(box)
    shield = FearShield(DummyVecEnv([Corridor]), corridor_pair_memory())
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ConfigError, match="epochs"):
            ShieldTeacher(shield, epochs=bad)


def test_teach_is_a_word_of_the_shield_that_leaves_old_specs_alone():
    assert parse("shield[teach=10]").shield.teach == 10
    assert str(parse("shield[cost=0.01]")) == "shield[cost=0.01]" and parse("shield").shield.teach == 0
    with pytest.raises(ConfigError, match="teach"):
        parse("shield[teach=-1]")


def stored_at_cell_three(executed: bool) -> tuple[np.ndarray, int]:
    """SAC on the shielded Box corridor: the actions its replay buffer holds for cell 3, the interventions."""
    from fir_memory.wrappers.teach import ExecutedActionReplay

    torch.set_num_threads(1)
    algorithm = type("ShieldedSAC", (ExecutedActionReplay, sb3.SAC), {}) if executed else sb3.SAC
    venv = FearShield(DummyVecEnv([BoxCorridor] * 2), corridor_box_memory(), seed=0)
    model = algorithm("MlpPolicy", venv, learning_starts=50, seed=0, device="cpu", buffer_size=1000)
    model.learn(300)
    filled = model.replay_buffer.pos
    obs = model.replay_buffer.observations[:filled].reshape(-1, 5)
    actions = model.replay_buffer.actions[:filled].reshape(-1)
    return actions[obs[:, 3] == 1], venv.interventions


def test_an_off_policy_learner_remembers_the_executed_action():
    proposed, interventions = stored_at_cell_three(executed=False)
    executed, again = stored_at_cell_three(executed=True)
    assert interventions == again > 0
    assert proposed.max() > 0.5  # the feared push it proposed, which the shield replaced
    assert executed.max() <= 0.5  # what the shield sent instead: no push into the hazard


def dqn_on_the_corridor(blocked_reward: float | None, steps: int = 3000) -> tuple[np.ndarray, object]:
    """DQN on the shielded corridor: its Q-values per cell, and the model."""
    from fir_memory.wrappers.teach import ExecutedActionReplay

    torch.set_num_threads(1)
    algorithm = type("ShieldedDQN", (ExecutedActionReplay, sb3.DQN), {})
    venv = FearShield(DummyVecEnv([Corridor]), corridor_pair_memory(), seed=0)
    model = algorithm(
        "MlpPolicy", venv, learning_starts=100, seed=0, device="cpu", buffer_size=5000, gamma=0.9,
        exploration_fraction=0.5, target_update_interval=100, blocked_reward=blocked_reward,
    )  # fmt: skip
    model.learn(steps)
    with torch.no_grad():
        q = model.q_net(torch.eye(5)).numpy()
    return q, model


def test_blocked_transitions_teach_an_off_policy_learner_what_its_shield_blocks():
    leaning, _ = dqn_on_the_corridor(None)
    taught, model = dqn_on_the_corridor(-1.0)
    # Without them forward's value in cell 3 is never learnt (the buffer holds the executed action only);
    # with them it heads for the blocked reward, and the greedy policy alone no longer steps into the hazard.
    assert taught[3, FORWARD] < 0 < taught[3, [0, 2]].min(), taught[3]  # rewards are >= 0: only the lesson
    assert leaning[3, FORWARD] > taught[3, FORWARD] + 0.5, (leaning[3], taught[3])
    assert np.argmax(taught[:3], axis=1).tolist() == [FORWARD] * 3  # forward still pays before cell 3
    filled = model.replay_buffer.pos
    rewards = model.replay_buffer.rewards[:filled, 0]
    actions = model.replay_buffer.actions[:filled, 0, 0]
    cells = model.replay_buffer.observations[:filled, 0].argmax(axis=1)
    blocked = rewards == -1.0
    assert blocked.sum() == model.blocked_transitions > 0
    assert (actions[blocked] == FORWARD).all() and (cells[blocked] == 3).all()
    assert model.replay_buffer.dones[:filled, 0][blocked].all()


def test_blocked_transitions_are_refused_where_they_cannot_be_stored():
    from fir_memory.wrappers.teach import ExecutedActionReplay

    algorithm = type("ShieldedDQN", (ExecutedActionReplay, sb3.DQN), {})
    two = FearShield(DummyVecEnv([Corridor] * 2), corridor_pair_memory(), seed=0)
    with pytest.raises(NotSupportedError, match="single environment, got 2"):
        algorithm("MlpPolicy", two, device="cpu", blocked_reward=-1.0)
    one = FearShield(DummyVecEnv([Corridor]), corridor_pair_memory(), seed=0)
    for bad in (float("nan"), float("inf"), True):
        with pytest.raises(ConfigError, match="blocked_reward"):
            algorithm("MlpPolicy", one, device="cpu", blocked_reward=bad)
