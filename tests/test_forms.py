"""The forms' grammar and stack are the core's: parse, print back, wrap any flavour, old paths warn."""

from __future__ import annotations

import importlib
import warnings

import numpy as np
import pytest
from gymnasium.vector import SyncVectorEnv
from stable_baselines3.common.vec_env import DummyVecEnv

from fir_memory import ConfigError
from fir_memory.forms import ExperienceSettings, FearForms, ShieldCost, ShieldRule, parse, wrap
from fir_memory.testing.wrappers import Corridor, _probe_backend, corridor_memory
from fir_memory.wrappers import env, sb3, vector


@pytest.mark.parametrize(
    "spec",
    [
        "shield",
        "shield[threshold=0.6,cost=0.01,fade=0:50000]+reward[price=0.3,out=50000:80000]",
        "shield[end=true,trial=0.05]+experience",
        "reward[in=0:20000,shape=cosine]+experience[phobia=false,others=2.0]",
        "shield[unsafe=1+3,replacement=2,mask=true,eval=drop]",
        "lagrangian[budget=0.1,max_lambda=10.0]",
    ],
)
def test_a_spec_prints_back_canonically_and_parses_to_the_same_forms(spec):
    forms = parse(spec)
    assert parse(str(forms)) == forms and str(parse(str(forms))) == str(forms)


def test_the_canonical_spec_stacks_in_order_and_leaves_defaults_out():
    forms = parse("reward[scale=0.01]+experience+shield[threshold=0.5,cost=0.02]")
    assert str(forms) == "shield[cost=0.02]+experience+reward[scale=0.01]"
    assert [form.name for form in forms.stacked()] == ["shield", "experience", "reward"]


def test_the_forms_give_the_core_settings_with_the_core_defaults():
    forms = parse("shield[threshold=0.6,fade=0:100]+reward[price=0.2]+experience[radius=2,far=5]")
    assert forms.shield.rule == ShieldRule(threshold=0.6)
    assert forms.shield.charges.schedule.weight(50) == pytest.approx(0.5)
    shaping = forms.reward.shaping(scale=0.05, gamma=0.9)
    assert (shaping.scale, shaping.death_price, shaping.gamma) == (0.05, 0.2, 0.9)
    assert (forms.experience.settings.radius, forms.experience.settings.far) == (2, 5)
    assert parse("lagrangian").lagrangian.settings.max_lambda == 100.0


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("wings", "unknown form 'wings'; the forms are shield, experience, reward, lagrangian"),
        ("shield+shield", "given twice"),
        ("shield[colour=red]", "has no setting 'colour'; its settings are threshold"),
        ("shield[threshold=1.5]", "shield[...].threshold must be a number in [0, 1)"),
        ("reward[in=40:20]", "start <= end"),
        ("reward[out=soon]", "reward[...].out must be a window"),
        ("shield[unsafe=left]", "shield[...].unsafe must be action indices"),
        ("experience", "experience needs a reward or a shield"),
        ("shield+", "cannot read"),
    ],
)
def test_a_bad_spec_is_refused_naming_what_was_wrong(spec, words):
    with pytest.raises(ConfigError) as caught:
        parse(spec)
    assert words in str(caught.value)


@pytest.mark.parametrize(
    ("make", "flavour"),
    [
        (Corridor, env),
        (lambda: DummyVecEnv([Corridor] * 2), sb3),
        (lambda: SyncVectorEnv([Corridor] * 2), vector),
    ],
    ids=["env", "sb3", "vector"],
)
def test_wrap_builds_the_one_order_in_each_flavour_and_masks_reach_the_top(make, flavour):
    with _probe_backend():
        spec = "reward+shield[unsafe=1,replacement=2]+experience+lagrangian"
        top = wrap(make(), corridor_memory(), spec, update_every=8)
        chain, current = [], top
        while type(current).__module__ == flavour.__name__:
            chain.append(type(current).__name__)
            current = getattr(current, "venv", None) or current.env
        assert chain == ["FearLagrangian", "FearReward", "FearExperience", "FearShield", "FearSignal"]
        top.reset()
        masks = np.stack(top.env_method("action_masks")) if flavour is sb3 else top.action_masks()
        assert np.atleast_2d(masks)[:, 1].all()  # the corridor's first view is not feared


def test_wrap_refuses_fear_without_a_memory_and_a_lagrangian_without_its_period():
    with pytest.raises(ConfigError, match="pass a fitted memory"):
        wrap(Corridor(), None, "shield")
    with pytest.raises(ConfigError, match="update_every"):
        wrap(Corridor(), None, "lagrangian")


def test_a_parsed_spec_is_taken_as_it_is():
    forms = parse("shield")
    assert parse(forms) is forms and isinstance(forms, FearForms)


OLD_PATHS = {
    "fir_memory.reward": ("FearReward", env.FearReward),
    "fir_memory.vec_reward": ("VecFearReward", sb3.FearReward),
    "fir_memory.gym_vector": ("GymVecFearShield", vector.FearShield),
    "fir_memory.shield": ("ShieldRule", ShieldRule),
    "fir_memory.vec_signal": ("VecFearSignal", sb3.FearSignal),
    "fir_memory.lagrangian": ("VecLagrangianCost", sb3.FearLagrangian),
    "fir_memory.vec_experience": ("VecFearExperience", sb3.FearExperience),
}


@pytest.mark.parametrize("module", sorted(OLD_PATHS))
def test_an_old_path_still_gives_its_name_and_warns_with_the_new_one(module):
    name, new = OLD_PATHS[module]
    old = importlib.import_module(module)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert getattr(old, name) is new
    assert len(caught) == 1 and caught[0].category is DeprecationWarning
    assert new.__module__ in str(caught[0].message) and new.__name__ in str(caught[0].message)
    with pytest.raises(AttributeError):
        old.NoSuchName  # noqa: B018


@pytest.mark.parametrize("seed", [-1, 1.5, 2**40, True])
def test_a_shield_or_experience_seed_that_is_no_seed_is_refused_with_a_library_error(seed):
    from fir_memory import InvalidArgumentError
    from fir_memory.forms.experience import ExperienceRecorder
    from fir_memory.forms.shield import ShieldStep

    with pytest.raises(InvalidArgumentError, match="seed must be an integer"):
        ShieldStep(ShieldRule(), ShieldCost(), 1, seed)
    with _probe_backend(), pytest.raises(InvalidArgumentError, match="seed must be an integer"):
        ExperienceRecorder(corridor_memory(), 1, ExperienceSettings(), seed)
