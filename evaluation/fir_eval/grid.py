"""The grid of an evaluation: conditions x environments x seeds.

A condition is ``none`` (plain PPO, no memory) or a backend spec such as
``knn[focus_sigma=1.0]``; the spec string labels it in every table. A cell is
keyed by everything that decides its result (the condition's fully resolved
backend config, the environment, the seed and the whole :class:`EvalConfig`), so
a changed setting makes a new cell rather than overwriting an old one.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from fir_eval.config import EvalConfig
from fir_memory.registry import backend_class, backend_names
from fir_memory.specs import BackendSpec, parse_spec, split_specs

NO_FEAR = "none"
"""The condition without a memory: plain PPO."""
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

    @classmethod
    def from_spec(cls, spec: BackendSpec | str) -> Condition:
        """Resolve a spec through the registry (imports that backend, validates its config)."""
        if isinstance(spec, str):
            spec = parse_spec(spec)
        if spec.name == NO_FEAR:
            return cls(NO_FEAR, None)
        config_class = backend_class(spec.name).config_class
        try:
            resolved = config_class.from_dict(dict(spec.config)).to_dict()
        except Exception as error:
            raise type(error)(f"condition {spec.label!r}: {error}") from error
        return cls(spec.label, spec.name, dict(spec.config), resolved)


def default_conditions(backends: str | Sequence[str] | None = None) -> list[Condition]:
    """``none``, ``oracle``, then every installed backend (or the ones named), each once.

    Args:
        backends: a comma-separated spec list or a list of specs; None for every installed backend.
    """
    if backends is None:
        specs = [parse_spec(name) for name in backend_names() if name != ORACLE]
    elif isinstance(backends, str):
        specs = split_specs(backends)
    else:
        specs = [parse_spec(spec) for spec in backends]
    labels = [NO_FEAR, ORACLE] + [spec.label for spec in specs]
    conditions, seen = [], set()
    for label in labels:
        if label not in seen:
            seen.add(label)
            conditions.append(Condition.from_spec(label))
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
            "condition": self.condition.label,
            "backend": self.condition.backend,
            "backend_config": self.condition.resolved,
            "env_id": self.env_id,
            "seed": self.seed,
            "config": self.config.to_dict(),
        }
        return hashlib.sha256(json.dumps(description, sort_keys=True).encode()).hexdigest()

    @property
    def label(self) -> str:
        """Short human label: condition / environment / seed."""
        env = self.env_id.removeprefix("MiniGrid-").removesuffix("-v0")
        return f"{self.condition.label} / {env} / seed {self.seed}"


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
