from dataclasses import dataclass

import pytest

import fir_memory
from fir_memory import ConfigError, MemoryConfig
from fir_memory.config import require


@dataclass
class ExampleConfig(MemoryConfig):
    size: int = 4
    """A positive integer."""
    rate: float = 0.5
    """A float."""
    limit: float | None = None
    """Optional."""

    def validate(self) -> None:
        super().validate()
        require(self, "size", self.size > 0, "a positive integer")


def test_defaults_are_valid():
    config = ExampleConfig()
    assert config.to_dict() == {
        "encoder": "minigrid",
        "focus_sigma": None,
        "channels": "object",
        "size": 4,
        "rate": 0.5,
        "limit": None,
    }


def test_an_int_given_for_a_float_field_becomes_a_float():
    config = ExampleConfig(rate=1, limit=2)
    assert isinstance(config.rate, float) and isinstance(config.limit, float)


@pytest.mark.parametrize(
    ("values", "field", "phrase"),
    [
        ({"size": "4"}, "size", "must be an integer"),
        ({"size": True}, "size", "must be an integer"),
        ({"size": 2.5}, "size", "must be an integer"),
        ({"size": 0}, "size", "a positive integer"),
        ({"rate": "fast"}, "rate", "must be a finite number"),
        ({"encoder": "pixels"}, "encoder", "one of 'minigrid', 'vector'"),
        ({"channels": "colour"}, "channels", "one of 'object', 'all'"),
        ({"focus_sigma": -1.0}, "focus_sigma", "a positive number"),
        ({"focus_sigma": 1.0, "encoder": "vector"}, "encoder", "when focus_sigma is set"),
    ],
)
def test_a_bad_value_names_the_field(values, field, phrase):
    with pytest.raises(ConfigError) as caught:
        ExampleConfig(**values)
    assert caught.value.field == field
    assert f"ExampleConfig.{field}" in str(caught.value)
    assert phrase in str(caught.value)


def test_an_unknown_field_is_refused_with_the_known_ones():
    with pytest.raises(ConfigError, match="has no field 'sise'.*size"):
        ExampleConfig.from_dict({"sise": 3})


def test_create_reports_bad_config_with_the_backend_and_field():
    with pytest.raises(
        ConfigError, match=r"backend 'knn'.*KNNConfig\.k must be a positive integer, got 0"
    ) as caught:
        fir_memory.create("knn", k=0)
    assert caught.value.field == "k"
    with pytest.raises(ConfigError, match="has no field 'kk'"):
        fir_memory.create("knn", kk=3)
