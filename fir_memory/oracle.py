"""The oracle: fear exactly when a hazard is in front, read off the observation.

It needs no examples and is the best any memory could do, so evaluations use it as
the upper reference beside plain PPO (no fear at all).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from fir_memory import minigrid_codes as codes
from fir_memory.config import MemoryConfig, require
from fir_memory.encoders import MiniGridEncoder
from fir_memory.memory import FearMemory


@dataclass
class OracleConfig(MemoryConfig):
    """The oracle reads MiniGrid images; focus and channels do not change its answer."""

    def validate(self) -> None:
        super().validate()
        require(self, "encoder", self.encoder == "minigrid", '"minigrid" (the oracle reads MiniGrid codes)')


class OracleMemory(FearMemory[OracleConfig]):
    """Fear 1.0 when the cell in front holds lava or a ball, else 0.0."""

    config_class = OracleConfig
    requires_fit = False

    def build(self, feature_dim: int) -> None:
        assert isinstance(self.encoder, MiniGridEncoder)
        cell = codes.FRONT_CELL[0] * codes.VIEW_SIZE + codes.FRONT_CELL[1]
        # The features that say "lava in front" and "ball in front".
        self._front_hazards = torch.tensor(
            [cell * self.encoder.block + obj for obj in codes.HAZARD_OBJECTS.values()]
        )

    def score(self, features: Tensor) -> Tensor:
        return (features.index_select(1, self._front_hazards).amax(dim=1) > 0).float()
