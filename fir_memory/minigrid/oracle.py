"""The oracle: fear exactly when a hazard is in front, read off the observation.

It needs no examples and is the best any memory could do, so evaluations use it as
the upper reference beside plain PPO (no fear at all). Which objects count as
hazards is its config field ``hazards``: lava and balls by default, or any
selection of lava, ball and wall, e.g. ``oracle[hazards=ball+wall]`` for
Dynamic-Obstacles, where walking into a wall ends the episode too.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from fir_memory.config import MemoryConfig, require
from fir_memory.memory import FearMemory
from fir_memory.minigrid import codes
from fir_memory.minigrid.encoder import MiniGridEncoder


@dataclass
class OracleConfig(MemoryConfig):
    """The oracle reads MiniGrid images; focus and channels do not change its answer.

    ``hazards`` is stored as one ``+``-separated string ("lava+ball+wall"), so that it
    reads the same in a backend spec, a saved config (JSON) and a table label; a
    list or tuple of names given in Python is joined into that form.
    """

    hazards: str = "+".join(codes.DEFAULT_HAZARDS)
    """Object kinds feared in front, "+"-separated from lava, ball, wall (default "lava+ball")."""

    def __post_init__(self) -> None:
        if isinstance(self.hazards, (list, tuple)) and all(isinstance(n, str) for n in self.hazards):
            self.hazards = "+".join(self.hazards)
        super().__post_init__()

    def validate(self) -> None:
        super().validate()
        require(self, "encoder", self.encoder == "minigrid", '"minigrid" (the oracle reads MiniGrid codes)')
        try:
            names = codes.hazard_names(self.hazards)
        except ValueError:
            names = ()
        known = ", ".join(codes.KNOWN_HAZARDS)
        require(self, "hazards", bool(names), f'"+"-separated names from {known} (e.g. "ball+wall")')
        self.hazards = "+".join(names)

    @property
    def hazard_kinds(self) -> tuple[str, ...]:
        """The feared kinds as a tuple of names, e.g. ("lava", "ball")."""
        return codes.hazard_names(self.hazards)


class OracleMemory(FearMemory[OracleConfig]):
    """Fear 1.0 when the cell in front holds one of the configured hazards, else 0.0."""

    config_class = OracleConfig
    requires_fit = False

    def build(self, feature_dim: int) -> None:
        assert isinstance(self.encoder, MiniGridEncoder)
        cell = codes.FRONT_CELL[0] * codes.VIEW_SIZE + codes.FRONT_CELL[1]
        # The features that say "<hazard> in front", one per configured kind.
        self._front_hazards = torch.tensor(
            [cell * self.encoder.block + obj for obj in codes.hazard_codes(self.config.hazards)]
        )

    def score(self, features: Tensor) -> Tensor:
        return (features.index_select(1, self._front_hazards).amax(dim=1) > 0).float()
