"""The NAM backend keeps the fear-memory contract, checked by fir_memory.testing.check_backend."""

from __future__ import annotations

from typing import Any

import pytest

from fir_memory.testing import check_backend


@pytest.mark.parametrize(
    "config",
    [
        {},
        {"erase_probability": 0.0, "write_mode": "sequential", "balance": "weight", "episodes": 40},
        {"encoder": "vector", "key_dim": 8, "episodes": 40, "calibration_episodes": 10},
    ],
    ids=["default", "additive-sequential", "vector"],
)
def test_the_backend_keeps_the_contract(config: dict[str, Any]) -> None:
    check_backend("nam", **config)
