"""Spec values that only look like numbers (issue 28, item 6): plain ASCII numbers parse, nothing else."""

from __future__ import annotations

import pytest

import fir_memory
from fir_memory.errors import ConfigError
from fir_memory.specs import parse_spec, parse_value


@pytest.mark.parametrize(
    "text, value",
    [("3", 3), ("-2", -2), ("+4", 4), ("0.5", 0.5), ("-.5", -0.5), ("2.", 2.0), ("1e-3", 1e-3), ("1E5", 1e5)],
)
def test_plain_numbers_parse(text, value):
    parsed = parse_value(text)
    assert parsed == value and type(parsed) is type(value)


@pytest.mark.parametrize(
    "text",
    [
        "1_0",
        "1_0.5",
        "\u0663",
        "\uff11\uff12",
        "\u00b2",
        "1e",
        "e5",
        ".",
        "inf",
        "-inf",
        "nan",
        "0x10",
        "1e1_0",
    ],
)
def test_anything_else_stays_text(text):
    assert parse_value(text) == text


@pytest.mark.parametrize("spec", ["knn[k=1_0]", "knn[k=\u0663]", "knn[k=\uff13]"])
def test_an_integer_field_refuses_digits_that_are_not_plain_ascii(spec):
    parsed = parse_spec(spec)
    assert isinstance(parsed.config["k"], str)
    with pytest.raises(ConfigError, match="k must be an integer") as caught:
        fir_memory.create(spec)
    assert caught.value.field == "k"
