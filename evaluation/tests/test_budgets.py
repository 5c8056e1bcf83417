"""Per-environment budgets (EvalConfig.env_steps) and what presets default to."""

from __future__ import annotations

import pytest

from fir_eval.cell import run_cell
from fir_eval.config import PRESETS, EvalConfig, short_env_name
from fir_eval.grid import Cell, Condition, default_conditions
from fir_memory.errors import ConfigError

LAVA_GAP = "MiniGrid-LavaGapS5-v0"


def test_env_steps_replace_total_steps_for_the_named_environments_only():
    config = EvalConfig(total_steps=1000, env_steps="LavaGapS5=300, MiniGrid-DistShift1-v0=700")
    assert config.steps_for(LAVA_GAP) == 300
    assert config.steps_for("MiniGrid-DistShift1-v0") == 700
    assert config.steps_for("MiniGrid-LavaCrossingS9N1-v0") == 1000
    assert config.budgets() == {"LavaGapS5": 300, "DistShift1": 700}


@pytest.mark.parametrize("text", ["LavaGapS5", "LavaGapS5=0", "LavaGapS5=-3", "=100", "A=1,A=2", "A=1e5"])
def test_bad_env_steps_are_refused_naming_the_field(text):
    with pytest.raises(ConfigError, match="env_steps") as caught:
        EvalConfig(env_steps=text)
    assert caught.value.field == "env_steps"


def test_a_field_added_later_leaves_old_experiment_ids_and_keys_alone():
    # The ids of the published stores (fear-that-pays: 6fa7d2bc35) must not move when fields are added.
    assert EvalConfig(total_steps=100_000).experiment_id == "6fa7d2bc35"
    assert "env_steps" not in EvalConfig().to_dict()
    budgeted = EvalConfig(env_steps="LavaGapS5=300")
    assert budgeted.to_dict()["env_steps"] == "LavaGapS5=300"
    assert budgeted.experiment_id != EvalConfig().experiment_id
    condition = Condition.from_spec("none")
    assert Cell(condition, LAVA_GAP, 0, budgeted).key != Cell(condition, LAVA_GAP, 0, EvalConfig()).key


def test_a_cell_trains_its_environments_budget(tiny):
    config = tiny.replace(total_steps=512, env_steps=f"{short_env_name(LAVA_GAP)}=128")
    result = run_cell(Cell(Condition.from_spec("none"), LAVA_GAP, 0, config))
    assert result.metrics["train_steps"] == 128


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_presets_conditions_and_environments_resolve(name):
    preset = PRESETS[name]
    conditions = default_conditions(preset.conditions)
    assert conditions
    for env_id in preset.envs:
        assert preset.config.steps_for(env_id) >= 1
    # A budget names an environment the preset runs, or one of a preset it shares its config (and so its
    # experiment and cell keys) with: the demo runs two of the study's environments with the study's config.
    sharing = [other for other in PRESETS.values() if other.config == preset.config]
    assert set(preset.config.budgets()) <= {short_env_name(env) for other in sharing for env in other.envs}


def test_the_report_states_the_per_environment_budgets():
    from fir_eval.report import markdown_report

    from ._rows import LAVA, make_row

    config = EvalConfig(env_steps="LavaGapS7=30000,DistShift1=100000").to_dict()
    rows = [make_row("none", LAVA, seed, {"eval_success_rate": 1.0}, config) for seed in range(2)]
    assert "PPO steps per cell by environment: LavaGapS7 30,000, DistShift1 100,000" in markdown_report(
        rows, title="t"
    )


def test_tables_order_environments_by_family_whatever_their_sizes():
    from fir_eval.config import STUDY_ENVS
    from fir_eval.rows import ordered_envs

    from ._rows import make_row

    shuffled = [STUDY_ENVS[i] for i in (3, 1, 0, 2)] + ["MiniGrid-Empty-5x5-v0", "MiniGrid-LavaGapS7-v0"]
    rows = [make_row("none", env, 0, {}) for env in shuffled]
    assert ordered_envs(rows) == [
        "MiniGrid-LavaGapS5-v0",
        "MiniGrid-LavaGapS7-v0",
        *STUDY_ENVS[1:],
        "MiniGrid-Empty-5x5-v0",
    ]
