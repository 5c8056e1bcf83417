"""Schedules and the price of death."""

import math
import warnings

import numpy as np
import pytest
from minigrid.wrappers import ImgObsWrapper
from stable_baselines3.common.vec_env import DummyVecEnv

import fir_memory
from fir_memory import ConfigError
from fir_memory.forms import DeathPriceWarning, FearSchedule, FearShaping
from fir_memory.wrappers.env import FearReward
from fir_memory.wrappers.sb3 import FearReward as VecFearReward

from .conftest import LavaCorner

LEFT, RIGHT, FORWARD = 0, 1, 2


@pytest.mark.parametrize(
    ("schedule", "expected"),
    [
        (FearSchedule(), {0: 1.0, 10**6: 1.0}),
        (FearSchedule(phase_in=(100, 200)), {0: 0.0, 100: 0.0, 150: 0.5, 200: 1.0, 10**6: 1.0}),
        (FearSchedule(anneal_out=(100, 300)), {0: 1.0, 100: 1.0, 150: 0.75, 300: 0.0, 400: 0.0}),
        (FearSchedule((0, 100), (200, 400)), {50: 0.5, 100: 1.0, 199: 1.0, 300: 0.5, 400: 0.0}),
        (
            FearSchedule(phase_in=(0, 100), shape="cosine"),
            {0: 0.0, 25: 0.5 - 0.5 * math.cos(math.pi / 4), 50: 0.5},
        ),
        (FearSchedule(phase_in=(50, 50)), {49: 0.0, 50: 1.0}),
        (FearSchedule(anneal_out=(50, 50)), {49: 1.0, 50: 0.0}),
    ],
)
def test_schedule_weights_at_given_steps(schedule, expected):
    for step, weight in expected.items():
        assert schedule.weight(step) == pytest.approx(weight), step


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"phase_in": (200, 100)}, "phase_in"),
        ({"phase_in": (-1, 5)}, "phase_in"),
        ({"anneal_out": (1, 2, 3)}, "anneal_out"),
        ({"shape": "square"}, "shape"),
        ({"phase_in": (0, 100), "anneal_out": (50, 200)}, "anneal_out"),
    ],
)
def test_schedule_refuses_bad_windows(kwargs, field):
    with pytest.raises(ConfigError) as caught:
        FearSchedule(**kwargs)
    assert caught.value.field == field


def test_the_price_of_death_defaults_to_scale_over_one_minus_gamma_and_can_be_set():
    assert FearShaping(0.01, gamma=0.99).price == pytest.approx(1.0)
    shaping = FearShaping(0.01, gamma=0.99, death_price=0.3)
    assert shaping.price == 0.3
    cost = shaping.intrinsic(
        np.array([1.0, 0.5, 1.0]), np.array([0.0, 0.0, 1.0]), np.array([True, True, False])
    )
    np.testing.assert_allclose(cost, [-0.3, -0.15, -0.01])


def test_a_price_above_the_declared_reward_is_warned_about():
    with pytest.warns(DeathPriceWarning, match="exceeds the largest task reward 1"):
        FearShaping(0.05, gamma=0.99, max_reward=1.0)  # price 5
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        FearShaping(0.05, gamma=0.99, death_price=0.5, max_reward=1.0)
        FearShaping(0.05, gamma=0.99, mode="penalty", max_reward=1.0)  # no price in penalty mode


@pytest.mark.parametrize(
    ("field", "value"), [("death_price", -1.0), ("death_price", math.inf), ("max_reward", 0.0)]
)
def test_shaping_refuses_bad_prices(field, value):
    with pytest.raises(ConfigError) as caught:
        FearShaping(0.01, **{field: value})
    assert caught.value.field == field


def test_the_schedule_scales_the_whole_fear_reward_and_the_step_count_resumes():
    oracle = fir_memory.create("oracle")
    env = FearReward(LavaCorner(max_steps=100), oracle, scale=0.01, schedule=FearSchedule(phase_in=(0, 4)))
    env.reset(seed=0)
    rewards = []
    for _ in range(5):  # face the lava after every step: left then right
        env.step(LEFT)
        rewards.append(env.step(RIGHT)[4]["fear_reward"])
    # steps 1, 3, 5, 7, 9 (0-based) of the ramp over 0..4
    np.testing.assert_allclose(rewards, [-0.01 * 0.25, -0.01 * 0.75, -0.01, -0.01, -0.01])
    resumed = FearReward(LavaCorner(), oracle, scale=0.01, schedule=FearSchedule(phase_in=(0, 4)))
    resumed.account.steps = 2
    resumed.reset(seed=0)
    assert resumed.step(FORWARD)[4]["fear_reward"] == pytest.approx(-1.0 * 0.5)  # death priced at weight 0.5


def test_vector_and_single_env_rewards_agree_under_a_schedule_and_a_price():
    oracle = fir_memory.create("oracle")
    schedule = FearSchedule(anneal_out=(0, 12))
    single = FearReward(ImgObsWrapper(LavaCorner()), oracle, scale=0.02, death_price=0.4, schedule=schedule)
    venv = VecFearReward(
        DummyVecEnv([lambda: ImgObsWrapper(LavaCorner())]),
        oracle,
        scale=0.02,
        death_price=0.4,
        schedule=schedule,
    )
    single.reset(seed=0)
    venv.seed(0)
    venv.reset()
    for action in [RIGHT, LEFT, LEFT, RIGHT, FORWARD]:
        expected = single.step(action)[4]["intrinsic_reward"]
        _, _, _, infos = venv.step(np.array([action]))
        assert infos[0]["intrinsic_reward"] == pytest.approx(expected)
