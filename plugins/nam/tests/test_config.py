"""Config validation: a bad value raises ConfigError naming the field."""

from __future__ import annotations

from typing import Any

import pytest

import fir_memory
from fir_memory import ConfigError
from fir_memory_nam import NAMConfig


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("key_dim", 0),
        ("key_dim", 2.5),
        ("write_probability", 0.0),
        ("write_probability", 1.5),
        ("erase_probability", -0.1),
        ("erase_probability", 2.0),
        ("erase_probability", "yes"),
        ("scale", 0.0),
        ("scale", float("inf")),
        ("calibration_episodes", -1),
        ("calibration_learning_rate", 0.0),
        ("balance", True),
        ("balance", "sometimes"),
        ("write_mode", "async"),
        ("write_order", "sorted"),
        ("key_bias", 1),
        ("episodes", -5),
        ("focus_sigma", 0.0),
    ],
)
def test_a_bad_value_names_its_field(field: str, value: Any) -> None:
    with pytest.raises(ConfigError, match=field) as caught:
        NAMConfig(**{field: value})
    assert caught.value.field == field


def test_create_validates_and_rejects_unknown_fields() -> None:
    with pytest.raises(ConfigError) as caught:
        fir_memory.create("nam", erase_probability=3.0)
    assert caught.value.field == "erase_probability"
    with pytest.raises(ConfigError, match="key_dimension") as unknown:
        fir_memory.create("nam", key_dimension=8)
    assert "key_dim" in str(unknown.value)


def test_the_edges_of_the_ranges_are_accepted() -> None:
    config = NAMConfig(write_probability=1, erase_probability=0, calibration_episodes=0, key_dim=1)
    assert config.write_probability == 1.0 and isinstance(config.write_probability, float)
    assert fir_memory.create("nam", focus_sigma=1.0, key_dim=4).config.focus_sigma == 1.0
