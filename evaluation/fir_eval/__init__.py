"""fir-eval: every fear-memory backend on the MiniGrid transfer environments, against PPO and the oracle.

The names below are imported on first use, so that reading a results store (``fir-eval report``,
``plot``, ``list``) does not import the trainer (stable-baselines3 and the cell runner).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from fir_eval.cell import CellResult, run_cell
    from fir_eval.config import PRESETS, TRANSFER_ENVS, EvalConfig, Preset
    from fir_eval.executors import RunSummary, run_grid
    from fir_eval.grid import Cell, Condition, build_grid, default_conditions
    from fir_eval.store import ResultStore, Row

__version__ = "0.1.0"

_HOMES = {
    "CellResult": "fir_eval.cell",
    "run_cell": "fir_eval.cell",
    "PRESETS": "fir_eval.config",
    "TRANSFER_ENVS": "fir_eval.config",
    "EvalConfig": "fir_eval.config",
    "Preset": "fir_eval.config",
    "RunSummary": "fir_eval.executors",
    "run_grid": "fir_eval.executors",
    "Cell": "fir_eval.grid",
    "Condition": "fir_eval.grid",
    "build_grid": "fir_eval.grid",
    "default_conditions": "fir_eval.grid",
    "ResultStore": "fir_eval.store",
    "Row": "fir_eval.store",
}
"""Each public name and the module it lives in."""

__all__ = [
    "PRESETS",
    "TRANSFER_ENVS",
    "Cell",
    "CellResult",
    "Condition",
    "EvalConfig",
    "Preset",
    "ResultStore",
    "Row",
    "RunSummary",
    "build_grid",
    "default_conditions",
    "run_cell",
    "run_grid",
]


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'fir_eval' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_HOMES])
