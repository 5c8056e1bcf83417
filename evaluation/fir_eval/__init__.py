"""fir-eval: every fear-memory backend on the MiniGrid transfer environments, against PPO and the oracle."""

from fir_eval.cell import CellResult, run_cell
from fir_eval.config import PRESETS, TRANSFER_ENVS, EvalConfig, Preset
from fir_eval.executors import RunSummary, run_grid
from fir_eval.grid import Cell, Condition, build_grid, default_conditions
from fir_eval.store import ResultStore, Row

__version__ = "0.1.0"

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
