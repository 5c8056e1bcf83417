"""Shared fixtures of the core tests."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import torch
from minigrid.core.grid import Grid
from minigrid.core.mission import MissionSpace
from minigrid.core.world_object import Goal, Lava
from minigrid.minigrid_env import MiniGridEnv

import fir_memory
from fir_memory import FearMemory, MemoryConfig
from fir_memory.dataset import PhobiaDataset
from fir_memory.minigrid.collection import collect
from fir_memory.testing import fixtures

phobia = fixtures.phobia  # the standard phobia data, shared by every suite


@pytest.fixture(scope="session")
def phobia_pair(phobia: tuple[PhobiaDataset, PhobiaDataset]) -> tuple[PhobiaDataset, PhobiaDataset]:
    """64 shots per class to fit on, and 256 per class of fresh rooms to measure on (``phobia``)."""
    return phobia


@pytest.fixture(scope="session")
def small_phobia() -> PhobiaDataset:
    return collect(8, seed=3)


class LavaCorner(MiniGridEnv):
    """A scripted 5x5 room: the agent at (1, 1) faces lava at (2, 1); the goal is at (1, 2).

    Actions from the start: forward dies in lava; right turns to face the goal;
    right then forward reaches the goal.
    """

    def __init__(self, max_steps: int = 50) -> None:
        super().__init__(
            mission_space=MissionSpace(mission_func=lambda: "reach the goal"),
            grid_size=5,
            max_steps=max_steps,
            see_through_walls=True,
        )

    def _gen_grid(self, width: int, height: int) -> None:
        self.grid = Grid(width, height)
        self.grid.wall_rect(0, 0, width, height)
        self.grid.set(2, 1, Lava())
        self.put_obj(Goal(), 1, 2)
        self.agent_pos = np.array((1, 1))
        self.agent_dir = 0
        self.mission = "reach the goal"


@pytest.fixture
def lava_corner() -> LavaCorner:
    return LavaCorner()


@dataclass
class ConstantConfig(MemoryConfig):
    """Config of a test memory whose fear is a constant."""

    value: float = 0.5
    """The fear of every observation."""


class ConstantMemory(FearMemory[ConstantConfig]):
    """A memory of constant fear, for testing the reward formula with values other than 0 and 1."""

    config_class = ConstantConfig
    requires_fit = False

    def score(self, features: torch.Tensor) -> torch.Tensor:
        return torch.full((features.shape[0],), self.config.value)


@pytest.fixture
def constant_memory():
    fir_memory.register_backend("test-constant", ConstantMemory, override=True)
    yield lambda value: fir_memory.create("test-constant", value=value)
    fir_memory.registry.unregister_backend("test-constant")
