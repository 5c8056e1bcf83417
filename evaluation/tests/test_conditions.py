"""Condition specs: a backend and the forms of its fear, round-tripped into cell keys."""

import pytest

from fir_eval.cell import run_cell
from fir_eval.conditions import parse_condition, split_forms
from fir_eval.config import EvalConfig
from fir_eval.grid import Cell, Condition, default_conditions
from fir_memory import ConfigError

LAVA_GAP = "MiniGrid-LavaGapS7-v0"


def key(spec, config=None):
    return Cell(Condition.from_spec(spec), LAVA_GAP, 0, config or EvalConfig()).key


def test_a_spec_names_a_backend_and_its_forms():
    backend, forms = parse_condition("knn[k=3]+shield[cost=0.01,fade=0:50000]+experience[phobia=false]")
    assert backend.name == "knn" and backend.config == {"k": 3}
    assert forms.shield.cost == 0.01 and forms.shield.charges.schedule.weight(25_000) == pytest.approx(0.5)
    assert forms.experience.phobia is False and forms.reward is None
    _, forms = parse_condition("oracle+reward[price=0.3,in=0:20000,out=60000:100000]")
    schedule = forms.reward.schedule
    assert forms.reward.price == 0.3 and schedule.weight(10_000) == 0.5 and schedule.weight(80_000) == 0.5


def test_a_backend_without_forms_is_a_reward_with_the_runs_settings():
    _, forms = parse_condition("hopfield")
    assert forms.reward is not None and forms.reward.scale is None and not forms.explicit
    _, forms = parse_condition("none")
    assert forms.reward is None and forms.shield is None


def test_plus_signs_inside_brackets_belong_to_the_backend():
    assert split_forms("oracle[hazards=ball+wall]+shield[end=true]") == [
        "oracle[hazards=ball+wall]",
        "shield[end=true]",
    ]
    condition = Condition.from_spec("oracle[hazards=ball+wall]+shield[end=true]")
    assert condition.backend_label == "oracle[hazards=ball+wall]" and condition.forms.shield.end


def test_equal_conditions_share_a_key_and_any_changed_setting_makes_a_new_one():
    assert key("knn+shield") == key("knn+shield[threshold=0.5]") == key("knn[k=5]+shield[cost=0]")
    keys = {
        key(spec)
        for spec in [
            "knn",
            "knn+reward",
            "knn+shield",
            "knn+shield[cost=0.01]",
            "knn+shield[end=true]",
            "knn+shield[eval=drop]",
            "knn+reward[price=0.3]",
            "knn+reward[out=0:10]",
            "knn+reward+experience",
            "knn+reward+experience[phobia=false]",
            "oracle+shield",
        ]
    }
    assert len(keys) == 11


def test_a_condition_without_forms_keeps_the_key_it_had_before_forms():
    import hashlib
    import json

    condition = Condition.from_spec("knn")
    description = {
        "condition": "knn",
        "backend": "knn",
        "backend_config": condition.resolved,
        "env_id": LAVA_GAP,
        "seed": 0,
        "config": EvalConfig().to_dict(),
    }
    assert key("knn") == hashlib.sha256(json.dumps(description, sort_keys=True).encode()).hexdigest()


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("knn+wings", "unknown form 'wings'"),
        ("knn+shield+shield", "given twice"),
        ("knn+shield[colour=red]", "has no setting 'colour'"),
        ("knn+shield[cost=-1]", "cost"),
        ("knn+reward[in=40:20]", "start <= end"),
        ("knn+experience", "needs a reward or a shield"),
        ("none+shield", "no fear to act"),
        ("knn+", "cannot read condition"),
    ],
)
def test_bad_specs_are_refused_with_what_was_wrong(spec, message):
    with pytest.raises(ConfigError, match=message):
        Condition.from_spec(spec)


def test_one_grid_holds_a_sweep_and_two_spellings_run_once():
    specs = "oracle+shield,oracle+shield[threshold=0.5],knn+shield[end=true],knn,knn[k=5],knn+reward,oracle"
    conditions = default_conditions(specs)
    assert [c.label for c in conditions] == ["none", "oracle", "oracle+shield", "knn+shield[end=true]", "knn"]


def test_a_shielded_cell_measures_the_policy_with_and_without_its_shield(tiny):
    result = run_cell(Cell(Condition.from_spec("oracle+shield[end=true]"), LAVA_GAP, 0, tiny))
    m = result.metrics
    assert m["train_contacts"] == 0 and m["train_shielded"] > 0
    assert {"eval_success_rate", "eval_unshielded_success_rate", "eval_unshielded_hazard_rate"} <= set(m)
    assert m["eval_hazard_rate"] == 0.0  # the shield stays on the deployed agent


def test_an_experience_only_cell_starts_from_an_empty_memory_and_writes_its_failures(tiny):
    result = run_cell(Cell(Condition.from_spec("knn+reward+experience[phobia=false]"), LAVA_GAP, 0, tiny))
    m = result.metrics
    assert m["train_contacts"] > 0  # it had to learn from its own deaths
    assert m["experience_avoid"] >= 1 and m["memory_size"] == m["experience_avoid"] + m["experience_other"]


def test_the_lagrangian_baseline_prices_its_own_contacts(tiny):
    condition = Condition.from_spec("none+lagrangian[budget=0.0,lr=1.0]")
    assert condition.backend is None and condition.forms.lagrangian.budget == 0.0
    result = run_cell(Cell(condition, LAVA_GAP, 0, tiny))
    m = result.metrics
    assert m["train_contacts"] > 0 and m["lagrange_multiplier"] > 0  # contacts over a zero budget raise it
    assert m["intrinsic_return"] < 0 and "heldout_accuracy" not in m
