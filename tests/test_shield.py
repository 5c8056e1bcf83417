"""The shield: exactly the marked actions in feared views are replaced, and charged."""

import numpy as np
import pytest
from minigrid.wrappers import ImgObsWrapper
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

import fir_memory
from fir_memory import ConfigError, FirMemoryError
from fir_memory.forms import FearSchedule, ShieldCost, ShieldRule
from fir_memory.minigrid.hazards import HazardMonitor
from fir_memory.wrappers.env import FearShield, FearSignal
from fir_memory.wrappers.sb3 import FearReward as VecFearReward
from fir_memory.wrappers.sb3 import FearShield as VecFearShield
from fir_memory.wrappers.sb3 import FearSignal as VecFearSignal

from .conftest import LavaCorner
from .test_reward import counted

LEFT, RIGHT, FORWARD, DONE = 0, 1, 2, 6


@pytest.fixture
def oracle():
    return fir_memory.create("oracle")


def test_the_rule_replaces_exactly_the_unsafe_actions_in_feared_views():
    rule = ShieldRule(threshold=0.5, unsafe_actions=(2, 3), replacement=6)
    fear = np.array([0.9, 0.9, 0.9, 0.5, 0.1, 1.0])
    actions = np.array([2, 3, 0, 2, 3, 1])
    replaced, blocked = rule.apply(fear, actions)
    np.testing.assert_array_equal(blocked, [True, True, False, False, False, False])
    np.testing.assert_array_equal(replaced, [6, 6, 0, 2, 3, 1])
    np.testing.assert_array_equal(actions, [2, 3, 0, 2, 3, 1])  # the input is left alone
    masks = rule.masks(fear, 7)
    assert masks.shape == (6, 7)
    np.testing.assert_array_equal(masks[0], [True, True, False, False, True, True, True])
    assert masks[3].all() and masks[4].all()


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"threshold": 1.0}, "threshold"),
        ({"unsafe_actions": ()}, "unsafe_actions"),
        ({"replacement": 2}, "replacement"),
    ],
)
def test_the_rule_refuses_bad_settings(kwargs, field):
    with pytest.raises(ConfigError) as caught:
        ShieldRule(**kwargs)
    assert caught.value.field == field


def test_a_shielded_agent_cannot_walk_into_the_lava_and_pays_for_trying(oracle):
    env = FearShield(LavaCorner(), oracle, cost=ShieldCost(cost=0.05))
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(FORWARD)  # facing lava: blocked
    assert not terminated and info["shielded"] and reward == pytest.approx(-0.05)
    assert info["shield_cost"] == pytest.approx(-0.05) and info["intrinsic_reward"] == pytest.approx(-0.05)
    assert tuple(env.unwrapped.agent_pos) == (1, 1)
    _, reward, _, _, info = env.step(RIGHT)  # a safe action passes untouched
    assert not info["shielded"] and reward == 0.0
    _, reward, terminated, _, info = env.step(FORWARD)  # forward in an unfeared view: the goal
    assert terminated and not info["shielded"] and reward > 0
    assert env.interventions == 1


def test_the_attempt_cost_fades_on_its_schedule(oracle):
    env = FearShield(LavaCorner(max_steps=100), oracle, cost=ShieldCost(0.1, FearSchedule(anneal_out=(0, 4))))
    env.reset(seed=0)
    costs = [env.step(FORWARD)[4]["shield_cost"] for _ in range(5)]
    np.testing.assert_allclose(costs, [-0.1, -0.075, -0.05, -0.025, 0.0])


def test_trials_let_a_share_of_blocked_actions_through_seeded(oracle):
    def trials(seed):
        env = FearShield(LavaCorner(max_steps=1000), oracle, cost=ShieldCost(trial=0.3), seed=seed)
        env.reset(seed=0)
        outcome = []
        for _ in range(200):
            _, _, terminated, _, info = env.step(FORWARD)
            outcome.append(info["shield_trial"])
            if terminated:  # a trial walked into the lava
                assert info["shield_trial"] and not info["shielded"]
                env.reset(seed=0)
        return outcome

    first = trials(1)
    assert 0.2 < np.mean(first) < 0.4
    assert first == trials(1) and first != trials(2)


def test_the_vector_shield_matches_the_single_env_shield_and_reads_the_shared_signal(oracle):
    def make():
        return ImgObsWrapper(LavaCorner())

    calls = counted(oracle)
    venv = VecFearSignal(DummyVecEnv([make, make]), oracle)
    venv = VecFearShield(venv, cost=ShieldCost(cost=0.05))
    venv = VecFearReward(venv, scale=0.01)  # no memory: the signal below is used
    venv.reset()
    _, rewards, dones, infos = venv.step(np.array([FORWARD, RIGHT]))
    assert not dones.any()
    assert infos[0]["shielded"] and not infos[1]["shielded"]
    # env 0: blocked (-0.05) and still facing lava (-0.01); env 1: turned to face the goal
    np.testing.assert_allclose(rewards, [-0.06, 0.0], atol=1e-6)
    assert infos[0]["intrinsic_reward"] == pytest.approx(-0.06)
    assert [shape[0] for shape in calls] == [2, 2]  # one call per vector step for both forms
    masks = np.stack(venv.env_method("action_masks"))
    assert masks.shape == (2, 7) and not masks[0, FORWARD] and masks[1].all()
    assert venv.has_attr("action_masks")


def test_a_memory_given_twice_is_refused(oracle):
    env = FearSignal(LavaCorner(), oracle)
    with pytest.raises(FirMemoryError, match="scored once"):
        FearShield(env, oracle)
    with pytest.raises(FirMemoryError, match="needs a memory"):
        FearShield(LavaCorner())


def test_maskable_ppo_takes_fear_masks_and_never_samples_a_masked_action(oracle):
    from sb3_contrib import MaskablePPO
    from sb3_contrib.common.maskable.utils import get_action_masks

    venv = VecFearShield(DummyVecEnv([lambda: ImgObsWrapper(LavaCorner())] * 2), oracle)
    model = MaskablePPO("MlpPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(64)
    obs = venv.reset()
    masks = get_action_masks(venv)
    assert not masks[:, FORWARD].any()  # both start facing the lava
    for seed in range(20):
        actions, _ = model.predict(obs, action_masks=masks, deterministic=False)
        assert FORWARD not in actions, seed


def test_an_emergency_stop_ends_the_episode_as_a_failure_without_the_contact(oracle):
    env = FearShield(HazardMonitor(LavaCorner()), oracle, cost=ShieldCost(cost=0.02, end=True))
    obs, _ = env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(FORWARD)
    assert terminated and not truncated and info["shield_stop"] and reward == pytest.approx(-0.02)
    assert tuple(env.unwrapped.agent_pos) == (1, 1)  # never entered the lava


def test_the_vector_emergency_stop_resets_the_env_reports_the_episode_and_prices_the_stop(oracle):
    def make():
        return ImgObsWrapper(HazardMonitor(LavaCorner()))

    calls = counted(oracle)
    venv = VecFearSignal(make_vec_env(make, n_envs=2, seed=0), oracle)
    venv = VecFearShield(venv, cost=ShieldCost(end=True))
    venv = VecFearReward(venv, scale=0.01, death_price=0.3)
    first = venv.reset()
    obs, rewards, dones, infos = venv.step(np.array([FORWARD, RIGHT]))
    assert dones.tolist() == [True, False]
    assert infos[0]["shield_stop"] and not infos[1]["shield_stop"]
    assert infos[0]["hazard"] is None  # no contact happened
    assert infos[0]["episode"] == {"r": 0.0, "l": 1, "t": 0.0}
    np.testing.assert_array_equal(infos[0]["terminal_observation"], first[0])  # the blocked view
    np.testing.assert_array_equal(obs[0], first[0])  # the next episode starts facing the lava again
    assert rewards[0] == pytest.approx(-0.3)  # priced as a death from a fully feared view
    _, _, dones, infos = venv.step(np.array([FORWARD, FORWARD]))  # env 0 stopped again; env 1 the goal
    assert dones.tolist() == [True, True] and infos[0]["shield_stop"] and infos[1]["episode"]["r"] > 0
    assert [shape[0] for shape in calls] == [
        2,
        2,
        1,
        3,
        1,
    ]  # reset; step; stop; 2 + 1; stop


def test_a_stop_on_the_time_limits_last_step_is_a_failure_not_a_truncation(oracle):
    venv = VecFearSignal(
        make_vec_env(lambda: ImgObsWrapper(HazardMonitor(LavaCorner(max_steps=1))), n_envs=1), oracle
    )
    venv = VecFearShield(venv, cost=ShieldCost(end=True))
    venv = VecFearReward(venv, scale=0.01, death_price=0.3)
    venv.reset()
    _, rewards, dones, infos = venv.step(np.array([FORWARD]))  # blocked on the only step: time is up too
    assert dones[0] and infos[0]["shield_stop"] and not infos[0]["TimeLimit.truncated"]
    assert rewards[0] == pytest.approx(-0.3)  # priced as a death, not a truncated step
