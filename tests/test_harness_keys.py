"""The harness's keys are pinned: results stores find their cells by them.

``EvalConfig.to_dict()``, ``EvalConfig.experiment_id``, ``Condition.identity`` and
``Cell.key`` must give the same values for every config and cell that existed
before, whatever changes in how configs are validated or what fields backends
gain. The values below were computed before such changes; the committed results
store is checked cell by cell.
"""

from __future__ import annotations

import json
import sqlite3
from contextlib import closing
from pathlib import Path

import pytest

pytest.importorskip("fir_eval")

from fir_eval.config import PRESETS, EvalConfig  # noqa: E402
from fir_eval.grid import Cell, Condition  # noqa: E402

STORE = Path(__file__).parents[1] / "evaluation" / "results" / "fear-that-pays" / "cells.sqlite"
LAVA_GAP = "MiniGrid-LavaGapS7-v0"

DEFAULT_DICT = {
    "total_steps": 20000, "n_envs": 8, "max_episode_steps": 400, "shots_per_class": 64,
    "heldout_per_class": 256, "transfer_samples": 1000, "fear_scale": 0.01, "fear_mode": "barrier",
    "fear_tau": 0.0, "hazards": "auto", "learning_rate": 0.001, "n_steps": 128, "batch_size": 256,
    "n_epochs": 4, "gamma": 0.99, "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.01,
    "vf_coef": 0.5, "max_grad_norm": 0.5, "features_dim": 128, "eval_episodes": 20, "curve_every": 1000,
}  # fmt: skip

CELL_KEYS = {
    "none": "c72687fde9f23f6ddeb954e1c9bfc48ed3499c02504e08f31a128aaf20f83b20",
    "oracle": "c7d9d432057df462d4ac7d4ca02a193178a2af6027faefcc725b9217a08b8a94",
    "knn": "546d9412ec18ecc6ede2c03d70c67b9c37d3c89fe73e47850264bdd9c15a98fb",
    "knn[focus_sigma=1.0]": "851c0e57368b39e8d5e06c761a502a17cee196374151280d451d6cf559ba9b8e",
    "hopfield": "0a893957b0d5d784ace0bbabaa142e18b7fbc2f5c50b03411517aca7329c835b",
    "nam": "737086f84bac2b283111ed63599b966cf89f4be20380fdb21f02e3213dd8f116",
    "ntm": "2208ff9e8f62c38e6badb3996707f21eaacc8c9fe99af185b308c04bdf9e2cfc",
    "oracle+shield[end=true]": "1d5d87547f663b2e4816492f7c913843f72a819b607a4445c7386739bd40c724",
    "knn+shield[end=true,trial=0.05]+experience": (
        "6ae84bd4af866bf807fe46325a029d0430f9290b9a87d80709d48602b90acf6e"
    ),
    "oracle+reward[price=0.2,out=50000:80000]": (
        "f837be80ddc3c095e71a79f26caf5fc613be638417413beba19d69d2fb20af1f"
    ),
    "none+lagrangian": "20a3c3b96c6135ba273e3b6e075dd242ae0c0eda0bfd71a39faa7e8a676bcbf6",
}

KNN_CONFIG = {
    "encoder": "minigrid", "focus_sigma": None, "channels": "object", "k": 5, "kernel": "inverse",
    "metric": "l2", "delta": 0.001, "bandwidth": 1.0,
}  # fmt: skip


def test_the_default_config_and_the_presets_keep_their_dict_and_experiment_id():
    assert EvalConfig().to_dict() == DEFAULT_DICT
    assert list(EvalConfig().to_dict()) == list(DEFAULT_DICT)  # the order too
    assert EvalConfig().experiment_id == "e48481aca0"
    pinned = {"paper": "e48481aca0", "standard": "6fa7d2bc35", "quick": "43dcb4ae11"}  # presets of then
    assert {name: PRESETS[name].config.experiment_id for name in pinned} == pinned


@pytest.mark.parametrize("spec", sorted(CELL_KEYS))
def test_cell_keys_are_what_they_were(spec):
    assert Cell(Condition.from_spec(spec), LAVA_GAP, 3, EvalConfig()).key == CELL_KEYS[spec]


def test_condition_identity_holds_the_backend_config_as_before():
    assert Condition.from_spec("knn").identity == {
        "backend": "knn",
        "backend_config": KNN_CONFIG,
        "condition": "knn",
    }
    assert Condition.from_spec("none").identity == {
        "backend": None,
        "backend_config": {},
        "condition": "none",
    }


def test_every_cell_of_the_committed_store_recomputes_its_key_and_experiment():
    if not STORE.exists():
        pytest.skip("no committed results store")
    with closing(sqlite3.connect(f"file:{STORE}?mode=ro&immutable=1", uri=True)) as db:
        rows = db.execute("SELECT key, experiment, condition, env_id, seed, config FROM cells").fetchall()
    assert len(rows) > 100
    conditions: dict[str, Condition] = {}
    for key, experiment, label, env_id, seed, config in rows:
        condition = conditions.setdefault(label, Condition.from_spec(label))
        settings = EvalConfig(**json.loads(config))
        assert settings.experiment_id == experiment, label
        assert Cell(condition, env_id, seed, settings).key == key, (label, env_id, seed)


def test_the_harness_config_is_validated_by_the_library_s_mechanism_and_rules():
    from fir_memory.errors import ConfigError
    from fir_memory.settings import Settings

    assert issubclass(EvalConfig, Settings)
    for field, value, words in [
        ("fear_tau", 1.0, "a number in [0, 1)"),  # the fear reward's own rule
        ("fear_scale", -0.1, "a number >= 0"),
        ("fear_mode", "dying", "one of 'barrier', 'penalty'"),
        ("n_envs", 0, "a positive integer"),
        ("n_envs", 2.5, "an integer"),
        ("learning_rate", float("nan"), "a finite number"),
        ("hazards", "fire", '"auto" or kinds like "lava+ball"'),
    ]:
        with pytest.raises(ConfigError) as caught:
            EvalConfig(**{field: value})
        assert caught.value.field == field and f"EvalConfig.{field} must be {words}" in str(caught.value)
    converted = EvalConfig(fear_scale=1, gamma=0)
    assert type(converted.fear_scale) is float and converted.to_dict()["gamma"] == 0.0
