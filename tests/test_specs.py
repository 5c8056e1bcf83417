from dataclasses import dataclass
from typing import Literal

import pytest

import fir_memory
from fir_memory import ConfigError, MemoryConfig
from fir_memory.specs import BackendSpec, parse_spec, split_specs


def test_a_plain_name_has_no_overrides():
    assert parse_spec("knn") == BackendSpec("knn", {})
    assert parse_spec("knn").label == "knn"


def test_overrides_are_typed():
    spec = parse_spec("ntm[target_accuracy=0.8,k=3,focus_sigma=None,learned=true,kernel=uniform]")
    assert spec.config == {
        "target_accuracy": 0.8,
        "k": 3,
        "focus_sigma": "None",
        "learned": True,
        "kernel": "uniform",
    }
    assert spec.label == "ntm[target_accuracy=0.8,k=3,focus_sigma=None,learned=true,kernel=uniform]"


def test_a_list_keeps_commas_inside_brackets():
    specs = split_specs("knn,knn[focus_sigma=1.0,k=3], ntm[target_accuracy=0.8]")
    assert [spec.label for spec in specs] == ["knn", "knn[focus_sigma=1.0,k=3]", "ntm[target_accuracy=0.8]"]


@pytest.mark.parametrize("text", ["knn[", "knn[k]", "[k=1]", "knn[k=1,k=2]", "k nn"])
def test_malformed_specs_are_refused(text):
    with pytest.raises(ConfigError):
        split_specs(text) if "," in text and "[" not in text else parse_spec(text)


@pytest.mark.parametrize("word", ["none", "None", "null"])
def test_a_field_that_may_be_none_reads_the_word_as_none(word):
    spec = parse_spec(f"oracle[focus_sigma={word}]")
    assert fir_memory.create(spec.name, **spec.config).config.focus_sigma is None
    assert spec.label == f"oracle[focus_sigma={word}]"


def test_a_field_whose_choices_include_none_keeps_the_word():
    @dataclass
    class Projected(MemoryConfig):
        projection: Literal["shared", "none"] = "shared"
        width: int | None = 4

    config = Projected.from_dict(parse_spec("x[projection=none,width=none]").config)
    assert (config.projection, config.width) == ("none", None)
    with pytest.raises(ConfigError, match="projection must be one of 'shared', 'none', got 'null'"):
        Projected.from_dict({"projection": "null"})
