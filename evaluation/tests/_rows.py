"""Hand-made result rows for the report tests: no training, every number chosen."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from fir_eval.config import EvalConfig
from fir_eval.store import Row

LAVA = "MiniGrid-LavaGapS7-v0"
SHIFT = "MiniGrid-DistShift1-v0"


def make_row(
    condition: str,
    env_id: str,
    seed: int,
    metrics: Mapping[str, Any],
    config: Mapping[str, Any] | None = None,
) -> Row:
    """One stored cell with the given metrics and no curves."""
    backend = None if condition == "none" else condition
    return Row(
        f"{condition}/{env_id}/{seed}", "exp", "paper", condition, backend, env_id, seed,
        dict(EvalConfig().to_dict() if config is None else config), {}, dict(metrics), [], None,
        {"fir-memory": "0.1.0"}, 1.0, "w", "run", float(seed),
    )  # fmt: skip


def rows_from(table: Mapping[tuple[str, str], Mapping[str, Sequence[Any]]]) -> list[Row]:
    """Rows from (condition, env) -> metric -> one value per seed (seed i gets the i-th value)."""
    rows = []
    for (condition, env), columns in table.items():
        seeds = len(next(iter(columns.values())))
        for seed in range(seeds):
            metrics = {name: values[seed] for name, values in columns.items()}
            rows.append(make_row(condition, env, seed, metrics))
    return rows
