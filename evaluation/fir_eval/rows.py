"""Reading stored rows: the conditions and environments they hold, and one metric's values."""

from __future__ import annotations

import math
import re
from collections.abc import Sequence

import numpy as np

from fir_eval.config import short_env_name
from fir_eval.grid import NO_FEAR, ORACLE
from fir_eval.store import Row

_NAME = re.compile(r"\s*([A-Za-z][A-Za-z0-9_\-]*)")


def backend_part(label: str) -> str:
    """The backend name a condition label starts with: ``oracle+shield`` and ``oracle[a=1]`` -> ``oracle``.

    Args:
        label: a condition label (a backend spec, perhaps with a shaping suffix).

    Returns:
        The leading name, or the whole label when it does not start with one.
    """
    match = _NAME.match(label)
    return match.group(1) if match else label


def ordered_conditions(rows: Sequence[Row]) -> list[str]:
    """``none``, ``oracle``, then the backends in alphabetical order."""
    labels = {row.condition for row in rows}
    first = [label for label in (NO_FEAR, ORACLE) if label in labels]
    return first + sorted(labels - set(first))


FAMILIES = ("LavaGap", "Dynamic-Obstacles", "LavaCrossing", "DistShift")
"""The order of the transfer environments' families in tables (that of TRANSFER_ENVS)."""


def ordered_envs(rows: Sequence[Row]) -> list[str]:
    """The environments of ``rows`` family by family (LavaGap, Dynamic-Obstacles, LavaCrossing,
    DistShift), then any others, by name within each."""

    def place(env_id: str) -> tuple[int, str]:
        name = short_env_name(env_id)
        family = next((i for i, f in enumerate(FAMILIES) if name.startswith(f)), len(FAMILIES))
        return family, name

    return sorted({row.env_id for row in rows}, key=place)


def metric_values(rows: Sequence[Row], condition: str, env: str, metric: str) -> np.ndarray:
    """Per-seed values of one metric (NaN where missing)."""
    values = [row.metrics.get(metric) for row in rows if row.condition == condition and row.env_id == env]
    return np.array([math.nan if value is None else float(value) for value in values], dtype=np.float64)
