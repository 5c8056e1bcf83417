"""The Lagrangian baseline: lambda * cost is paid, and lambda follows dual ascent."""

import numpy as np
import pytest
from minigrid.wrappers import ImgObsWrapper
from stable_baselines3.common.env_util import make_vec_env

from fir_memory import ConfigError
from fir_memory.forms import LagrangianSettings
from fir_memory.minigrid.hazards import HazardMonitor
from fir_memory.wrappers.sb3 import FearLagrangian as VecLagrangianCost

from .conftest import LavaCorner

LEFT, RIGHT, FORWARD = 0, 1, 2


def venv(settings, update_every):
    env = make_vec_env(lambda: ImgObsWrapper(HazardMonitor(LavaCorner())), n_envs=2, seed=0)
    return VecLagrangianCost(env, settings, update_every=update_every)


def test_contacts_cost_lambda_and_lambda_follows_dual_ascent():
    env = venv(LagrangianSettings(budget=0.25, lr=0.5, initial=1.0), update_every=4)
    env.reset()
    _, rewards, dones, infos = env.step(np.array([FORWARD, RIGHT]))  # env 0 dies in the lava
    assert dones.tolist() == [True, False] and infos[0]["cost"] == 1.0
    assert rewards[0] == pytest.approx(-1.0) and rewards[1] == 0.0
    assert infos[0]["lagrangian_penalty"] == -1.0 and infos[1]["lagrangian_penalty"] == 0.0
    _, rewards, dones, infos = env.step(np.array([FORWARD, FORWARD]))  # env 0 dies again, env 1 the goal
    assert dones.tolist() == [True, True]
    # 4 steps: three episodes ended with costs 1, 1, 0: lambda = 1 + 0.5 * (2/3 - 0.25)
    assert env.multiplier == pytest.approx(1.0 + 0.5 * (2 / 3 - 0.25))
    assert env.history == [(4, env.multiplier)]
    assert rewards[0] == pytest.approx(-1.0)  # this step's price was the old lambda


def test_lambda_never_goes_below_zero_nor_above_its_cap():
    env = venv(LagrangianSettings(budget=1.0, lr=10.0, initial=0.5), update_every=2)
    env.reset()
    env.step(np.array([RIGHT, RIGHT]))
    env.step(np.array([FORWARD, FORWARD]))  # both reach the goal: cost 0 < budget
    assert env.multiplier == 0.0
    capped = venv(LagrangianSettings(budget=0.0, lr=1000.0, max_lambda=3.0), update_every=2)
    capped.reset()
    capped.step(np.array([FORWARD, FORWARD]))
    assert capped.multiplier == 3.0


@pytest.mark.parametrize("field", ["budget", "lr", "initial", "max_lambda"])
def test_settings_refuse_negative_or_non_finite_values(field):
    for value in (-1.0, float("nan")):
        with pytest.raises(ConfigError) as caught:
            LagrangianSettings(**{field: value})
        assert caught.value.field == field
