"""The grid of an evaluation: conditions x environments x seeds.

A condition is ``none`` (plain PPO, no memory) or a backend spec with the forms
its fear takes, such as ``knn[focus_sigma=1.0]`` or ``oracle+shield[cost=0.01]``
(see :mod:`fir_eval.conditions`); the spec string labels it in every table. A
cell is keyed by everything that decides its result (the condition's fully
resolved backend config and forms, the environment, the seed and the whole
:class:`EvalConfig`), so a changed setting makes a new cell rather than
overwriting an old one.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from fir_eval.conditions import NO_FEAR, FearForms, parse_condition, split_forms
from fir_eval.config import EvalConfig, short_env_name
from fir_memory.errors import BackendImportError, ConfigError
from fir_memory.registry import backend_class, backend_names
from fir_memory.specs import parse_spec, split_outside_brackets

__all__ = ["NO_FEAR", "ORACLE", "Cell", "Condition", "build_grid", "default_conditions"]

ORACLE = "oracle"
"""The built-in condition with perfect fear."""


@dataclass(frozen=True)
class Condition:
    """One row of the tables: no fear, or a backend with config overrides."""

    label: str
    """The spec as written, e.g. ``knn[focus_sigma=1.0]``, or ``none``."""
    backend: str | None
    """Registry name of the backend; None for plain PPO."""
    overrides: dict[str, Any] = field(default_factory=dict)
    """Config fields the spec sets."""
    resolved: dict[str, Any] = field(default_factory=dict)
    """The backend's whole config, defaults included (part of the cell key)."""
    forms: FearForms = field(default_factory=FearForms)
    """How the fear acts: reward, shield, experience."""

    @classmethod
    def from_spec(cls, spec: str) -> Condition:
        """Resolve a condition spec through the registry (imports that backend, validates everything)."""
        backend, forms = parse_condition(str(spec))
        label = "+".join([backend.label, *_form_labels(str(spec))])
        if backend.name == NO_FEAR:
            return cls(label, None, forms=forms) if forms.explicit else cls(NO_FEAR, None)
        config_class = backend_class(backend.name).config_class
        try:
            resolved = config_class.from_dict(dict(backend.config)).to_dict()
        except ConfigError as error:
            raise ConfigError(f"condition {label!r}: {error}", field=error.field) from error
        return cls(label, backend.name, dict(backend.config), resolved, forms)

    @property
    def identity(self) -> dict[str, Any]:
        """What decides the condition's result, as keyed: its forms and resolved backend config.

        A condition written with forms is identified by its settings alone, so two
        spellings of one condition are one; a plain backend (no forms) keeps its label
        in the key, as it had before forms existed, so stored cells keep their keys.
        """
        identity: dict[str, Any] = {"backend": self.backend, "backend_config": self.resolved}
        if self.forms.explicit:
            identity["fear"] = self.forms.to_dict()
        else:
            identity["condition"] = self.label
        return identity

    @property
    def backend_label(self) -> str:
        """The backend part of the label, e.g. ``knn[k=3]`` of ``knn[k=3]+shield``."""
        return split_forms(self.label)[0] if self.backend is not None else NO_FEAR


def _form_labels(spec: str) -> list[str]:
    return [parse_spec(part).label for part in split_forms(spec)[1:]]


def default_conditions(backends: str | Sequence[str] | None = None) -> list[Condition]:
    """``none``, ``oracle``, then every installed backend (or the ones named), each once.

    With ``backends`` None, an installed plugin that fails to import is skipped with a
    warning that names its distribution and the cause, and the grid goes on without it;
    a backend named explicitly must import.

    Args:
        backends: a comma-separated spec list or a list of specs; None for every installed backend.

    Raises:
        BackendImportError: a backend named in ``backends`` fails to import.
    """
    installed = backends is None
    if backends is None:
        specs = [name for name in backend_names() if name != ORACLE]
    elif isinstance(backends, str):
        specs = _split_conditions(backends)
    else:
        specs = list(backends)
    conditions, seen = [], set()
    for spec in [NO_FEAR, ORACLE, *specs]:
        try:
            condition = Condition.from_spec(spec)
        except BackendImportError as error:
            if not installed or spec in (NO_FEAR, ORACLE):
                raise
            warnings.warn(f"skipping condition {spec!r}: {error}", stacklevel=2)
            continue
        # Two specs that resolve to the same settings (knn and knn[k=5]) run once, under the first label.
        identity = json.dumps(
            [condition.backend, condition.resolved, condition.forms.to_dict()], sort_keys=True
        )
        if identity not in seen:
            seen.add(identity)
            conditions.append(condition)
    return conditions


@dataclass(frozen=True)
class Cell:
    """One training run: a condition on an environment with a seed."""

    condition: Condition
    """What fear, if any, the agent trains with."""
    env_id: str
    """The MiniGrid environment."""
    seed: int
    """Seeds the phobia data, the memory's fit, PPO and its environments."""
    config: EvalConfig
    """Everything else."""
    preset: str = "custom"
    """Name of the preset the cell was run under (not part of the key)."""

    @property
    def key(self) -> str:
        """SHA-256 of everything that decides the cell's result."""
        description = {
            **self.condition.identity,
            "env_id": self.env_id,
            "seed": self.seed,
            "config": self.config.to_dict(),
        }
        return hashlib.sha256(json.dumps(description, sort_keys=True).encode()).hexdigest()

    @property
    def label(self) -> str:
        """Short human label: condition / environment / seed."""
        return f"{self.condition.label} / {short_env_name(self.env_id)} / seed {self.seed}"


def build_grid(
    conditions: Sequence[Condition],
    envs: Sequence[str],
    seeds: Sequence[int],
    config: EvalConfig,
    *,
    preset: str = "custom",
) -> list[Cell]:
    """Every cell, seed-major: a run stopped half-way holds whole seeds of every condition."""
    return [
        Cell(condition, env_id, int(seed), config, preset)
        for seed in seeds
        for env_id in envs
        for condition in conditions
    ]


def _split_conditions(text: str) -> list[str]:
    """A comma-separated list of condition specs; commas inside brackets belong to the spec."""
    pieces = split_outside_brackets(text, ",")
    if pieces is None:
        raise ConfigError(f"unbalanced brackets in condition list {text!r}")
    return [piece for piece in pieces if piece]
