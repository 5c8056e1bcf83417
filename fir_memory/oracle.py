"""The oracle: fear exactly when a hazard is in front, read off the observation.

It needs no examples and is the best any memory could do, so evaluations use it as
the upper reference beside plain PPO (no fear at all).
"""

from __future__ import annotations

from dataclasses import dataclass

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

    def score(self, features: Tensor) -> Tensor:
        assert isinstance(self.encoder, MiniGridEncoder)
        front = self.encoder.cell_view(features)[:, codes.FRONT_CELL[0], codes.FRONT_CELL[1]]
        hazards = list(codes.HAZARD_OBJECTS.values())
        return (front[:, hazards] > 0).any(dim=1).float()
