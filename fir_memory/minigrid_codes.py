"""Facts about MiniGrid's symbolic observation that the whole library relies on.

MiniGrid's partial view is an array ``image[x, y, channel]`` of shape (7, 7, 3)
holding the object, colour and state code of each cell. The agent sits at
``image[3, 6]`` facing up (towards smaller y), so the cell in front of it is
``image[3, 5]``.
"""

from __future__ import annotations

import numpy as np
from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX, STATE_TO_IDX

VIEW_SIZE = 7
"""Side of MiniGrid's default partial view."""

CHANNELS = 3
"""Codes per cell: object, colour, state."""

NUM_OBJECTS = len(OBJECT_TO_IDX)
NUM_COLORS = len(COLOR_TO_IDX)
NUM_STATES = len(STATE_TO_IDX)

AGENT_CELL = (VIEW_SIZE // 2, VIEW_SIZE - 1)
"""(x, y) of the agent in its own view."""

FRONT_CELL = (VIEW_SIZE // 2, VIEW_SIZE - 2)
"""(x, y) of the cell the agent faces."""

UNSEEN = OBJECT_TO_IDX["unseen"]
WALL = OBJECT_TO_IDX["wall"]
BALL = OBJECT_TO_IDX["ball"]
LAVA = OBJECT_TO_IDX["lava"]

HAZARD_OBJECTS: dict[str, int] = {"lava": LAVA, "ball": BALL}
"""The objects a fear memory should fear, by name."""


def front_objects(images: np.ndarray) -> np.ndarray:
    """Object code of the cell in front of the agent.

    Args:
        images: symbolic images of shape (..., 7, 7, 3).

    Returns:
        Integer array of shape ``images.shape[:-3]``.
    """
    return np.asarray(images)[..., FRONT_CELL[0], FRONT_CELL[1], 0]


def oracle_labels(images: np.ndarray) -> np.ndarray:
    """1 where lava or a ball is in the cell in front of the agent, else 0.

    Args:
        images: symbolic images of shape (..., 7, 7, 3).

    Returns:
        int64 array of shape ``images.shape[:-3]``.
    """
    front = front_objects(images)
    return np.isin(front, list(HAZARD_OBJECTS.values())).astype(np.int64)
