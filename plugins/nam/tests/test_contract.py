"""The NAM backend keeps the fear-memory contract: one test per config and contract point."""

from __future__ import annotations

from fir_memory.testing import BackendCheck, parametrize_backend_checks

ADDITIVE = {"erase_probability": 0.0, "write_mode": "sequential", "balance": "weight", "episodes": 40}
"""Additive, sequential writes: the other write mode."""


@parametrize_backend_checks(
    "nam",
    configs=[{}, ADDITIVE, {"encoder": "vector", "key_dim": 8, "episodes": 40, "calibration_episodes": 10}],
)
def test_the_backend_keeps_the_contract(check: BackendCheck) -> None:
    check()  # ids from nam-create to nam[encoder=vector,key_dim=8,...]-clear
