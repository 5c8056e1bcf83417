"""One validation mechanism for every settings dataclass (fir_memory.settings)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
import pytest

from fir_memory import ConfigError, MemoryConfig
from fir_memory.forms import (
    ExperienceSettings,
    FearSchedule,
    FearShaping,
    LagrangianSettings,
    ShieldCost,
    ShieldRule,
)
from fir_memory.forms.shaping import check_fear_reward
from fir_memory.settings import Settings, require


@dataclass(frozen=True)
class Example(Settings):
    count: int = 1
    """An integer."""
    share: float = 0.5
    """A number."""
    flag: bool = False
    """A flag."""
    kind: Literal["a", "b"] = "a"
    """One of two."""
    window: tuple[int, int] | None = None
    """A pair of integers, or None."""
    actions: tuple[int, ...] = (2,)
    """Any number of integers."""
    schedule: FearSchedule = FearSchedule()
    """A settings object inside."""
    later: int = 0
    """A field added after dicts were stored."""

    ADDED_LATER: ClassVar[dict[str, int]] = {"later": 0}

    def validate(self) -> None:
        require(self, "count", self.count >= 1, "a positive integer")


def test_values_are_converted_to_their_hints_even_when_frozen():
    example = Example(count=np.int64(3), share=1, window=[0, 5], actions=np.array([1, 2]))
    assert example.count == 3 and type(example.count) is int
    assert example.share == 1.0 and type(example.share) is float
    assert example.window == (0, 5) and example.actions == (1, 2)
    assert all(type(action) is int for action in example.actions)
    assert Example(window="none").window is None


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [
        ("count", 1.5, "an integer"),
        ("count", True, "an integer"),
        ("share", float("inf"), "a finite number"),
        ("share", 1e39, "a finite number"),
        ("share", "0.5", "a finite number"),
        ("flag", 1, "true or false"),
        ("kind", "c", "one of 'a', 'b'"),
        ("window", (1, 2, 3), "a sequence of 2 integers or None"),
        ("window", (1, 2.5), "a sequence of 2 integers or None"),
        ("actions", "2", "a sequence of integers"),
        ("schedule", "linear", "a FearSchedule"),
        ("count", 0, "a positive integer"),
    ],
)
def test_a_bad_value_names_its_field_and_what_was_expected(field, value, words):
    with pytest.raises(ConfigError) as caught:
        Example(**{field: value})
    assert caught.value.field == field
    assert str(caught.value).startswith(f"Example.{field} must be {words}, got ")


def test_fields_added_later_stay_out_of_dicts_at_their_default():
    assert "later" not in Example().to_dict()
    assert Example(later=2).to_dict()["later"] == 2
    assert Example().to_dict()["schedule"] == {"phase_in": None, "anneal_out": None, "shape": "linear"}


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: FearShaping(scale=-1.0), "scale"),
        (lambda: FearShaping(0.01, mode="dying"), "mode"),
        (lambda: FearShaping(0.01, tau=1.0), "tau"),
        (lambda: FearShaping(0.01, gamma=1), "gamma"),
        (lambda: FearShaping(0.01, death_price=-0.1), "death_price"),
        (lambda: FearShaping(0.01, schedule=None), "schedule"),
        (lambda: ShieldRule(threshold=1.0), "threshold"),
        (lambda: ShieldRule(unsafe_actions=()), "unsafe_actions"),
        (lambda: ShieldRule(replacement=2), "replacement"),
        (lambda: ShieldCost(cost=-1.0), "cost"),
        (lambda: ShieldCost(end=1), "end"),
        (lambda: ExperienceSettings(far=0), "far"),
        (lambda: ExperienceSettings(dedupe="yes"), "dedupe"),
        (lambda: LagrangianSettings(lr=-0.1), "lr"),
        (lambda: FearSchedule(phase_in=(5, 1)), "phase_in"),
        (lambda: FearSchedule(phase_in=(0, 10), anneal_out=(5, 20)), "anneal_out"),
        (lambda: FearSchedule(shape="square"), "shape"),
        (lambda: MemoryConfig(channels="some"), "channels"),
    ],
)
def test_every_settings_class_refuses_bad_values_the_same_way(make, field):
    with pytest.raises(ConfigError) as caught:
        make()
    assert caught.value.field == field
    assert f".{field} must be " in str(caught.value)


def test_every_settings_class_is_one_of_the_mechanism():
    for cls in (FearShaping, ShieldRule, ShieldCost, ExperienceSettings, LagrangianSettings, FearSchedule):
        assert issubclass(cls, Settings)
    assert issubclass(MemoryConfig, Settings)


def test_the_fear_reward_rules_are_one_function_applied_to_any_field_names():
    @dataclass(frozen=True)
    class Harness(Settings):
        fear_scale: float = 0.01
        """A scale."""
        fear_tau: float = 0.0
        """A threshold."""
        gamma: float = 0.99
        """A discount."""

        def validate(self) -> None:
            check_fear_reward(self, scale="fear_scale", tau="fear_tau")

    with pytest.raises(ConfigError) as caught:
        Harness(fear_tau=1.5)
    assert caught.value.field == "fear_tau" and "a number in [0, 1)" in str(caught.value)
    with pytest.raises(ConfigError) as caught:
        FearShaping(0.01, tau=1.5)
    assert caught.value.field == "tau" and "a number in [0, 1)" in str(caught.value)
