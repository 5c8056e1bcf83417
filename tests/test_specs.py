import pytest

from fir_memory import ConfigError
from fir_memory.specs import BackendSpec, parse_spec, split_specs


def test_a_plain_name_has_no_overrides():
    assert parse_spec("knn") == BackendSpec("knn", {})
    assert parse_spec("knn").label == "knn"


def test_overrides_are_typed():
    spec = parse_spec("ntm[target_accuracy=0.8,k=3,focus_sigma=None,learned=true,kernel=uniform]")
    assert spec.config == {
        "target_accuracy": 0.8,
        "k": 3,
        "focus_sigma": None,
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
