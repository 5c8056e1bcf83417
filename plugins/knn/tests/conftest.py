"""Shared fixtures: the standard phobia data, shared by every suite."""

from __future__ import annotations

from fir_memory.testing import fixtures

phobia = fixtures.phobia  # 64 shots per class of Empty rooms to fit on, 256 per class held out (seed 0)
cartpole_danger = fixtures.cartpole_danger  # the CartPole danger task, seeds 0-2
