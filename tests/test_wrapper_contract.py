"""The three flavours of fear wrappers keep one contract, and a flavour that breaks a point is named."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from fir_memory import ConfigError
from fir_memory.testing.wrappers import WRAPPER_POINTS, WrapperContractError, check_fear_wrappers
from fir_memory.wrappers import env, sb3, vector

CLASSES = ("FearSignal", "FearReward", "FearShield", "FearExperience", "FearLagrangian")


def flavour(module, **replaced):
    """A flavour module's five classes, some replaced."""
    return SimpleNamespace(**{name: replaced.get(name, getattr(module, name)) for name in CLASSES})


def test_the_three_flavours_keep_the_contract():
    check_fear_wrappers()


class DoubledReward(sb3.FearReward):
    def step_wait(self):
        obs, rewards, dones, infos = super().step_wait()
        extra = np.array([info["fear_reward"] for info in infos], dtype=np.float32)
        return obs, rewards + extra, dones, infos


class OpenMasks(vector.FearShield):
    def action_masks(self):
        return np.ones_like(super().action_masks())


class Forgetful(vector.FearExperience):
    def step(self, actions):
        return self.env.step(actions)


class ChattyShield(sb3.FearShield):
    def step_wait(self):
        obs, rewards, dones, infos = super().step_wait()
        for info in infos:
            info["fear"] = 0.0 if info["shielded"] else info["fear"]
        return obs, rewards, dones, infos


class Careless(env.FearShield):
    def step(self, action):
        if self.signal.current_fear is None:  # steps the bare env before reset, past the signal
            return self.signal.env.step(action)
        return super().step(action)


class NoBatchCheck(vector.FearShield):
    def step(self, actions):
        return super().step(np.asarray(actions)[: self.num_envs])


@pytest.mark.parametrize(
    ("name", "broken", "point"),
    [
        ("sb3", flavour(sb3, FearReward=DoubledReward), "rewards"),
        ("vector", flavour(vector, FearShield=OpenMasks), "masks"),
        ("vector", flavour(vector, FearExperience=Forgetful), "memory writes"),
        ("sb3", flavour(sb3, FearShield=ChattyShield), "info values"),
        ("env", flavour(env, FearShield=Careless), "step before reset"),
        ("vector", flavour(vector, FearShield=NoBatchCheck), "batch size"),
    ],
    ids=["reward", "masks", "writes", "info", "reset", "batch"],
)
def test_a_flavour_that_breaks_one_point_fails_naming_it(name, broken, point):
    flavours = {"env": env, "sb3": sb3, "vector": vector, name: broken}
    with pytest.raises(WrapperContractError) as caught:
        check_fear_wrappers(flavours)
    assert caught.value.point == point and caught.value.flavour == name and point in WRAPPER_POINTS
    assert point in str(caught.value)


def test_unknown_flavours_are_refused_with_the_known_ones():
    with pytest.raises(ConfigError, match="env, sb3, vector"):
        check_fear_wrappers({"gym": env})
