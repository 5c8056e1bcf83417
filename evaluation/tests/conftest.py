"""Shared fixtures of the harness tests: a tiny budget that keeps each cell to a few seconds."""

from __future__ import annotations

import pytest

from fir_eval.config import EvalConfig

TINY = {
    "total_steps": 256,
    "n_envs": 2,
    "n_steps": 64,
    "batch_size": 64,
    "n_epochs": 1,
    "shots_per_class": 8,
    "heldout_per_class": 16,
    "transfer_samples": 40,
    "eval_episodes": 3,
    "curve_every": 64,
    "max_episode_steps": 60,
}
"""EvalConfig fields of a budget small enough for tests."""

TIMING = ("fit_seconds", "train_seconds", "steps_per_second", "eval_seconds")
"""Metrics that measure the machine rather than the run."""


@pytest.fixture
def tiny() -> EvalConfig:
    return EvalConfig(**TINY)


def tiny_cli_args() -> list[str]:
    """The tiny budget as ``fir-eval run --set`` arguments."""
    return [arg for key, value in TINY.items() for arg in ("--set", f"{key}={value}")]


def without_timing(metrics: dict) -> dict:
    return {key: value for key, value in metrics.items() if key not in TIMING}
