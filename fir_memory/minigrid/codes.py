"""Facts about MiniGrid's symbolic observation that the whole library relies on.

MiniGrid's partial view is an array ``image[x, y, channel]`` of shape (7, 7, 3)
holding the object, colour and state code of each cell. The agent sits at
``image[3, 6]`` facing up (towards smaller y), so the cell in front of it is
``image[3, 5]``.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX, STATE_TO_IDX

from fir_memory.errors import ConfigError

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

KNOWN_HAZARDS: dict[str, int] = {"lava": LAVA, "ball": BALL, "wall": WALL}
"""Every object a fear memory can be asked to fear, by name."""

DEFAULT_HAZARDS: tuple[str, ...] = ("lava", "ball")
"""The hazards feared unless others are asked for: walls are harmless in most rooms."""

HAZARD_OBJECTS: dict[str, int] = {name: KNOWN_HAZARDS[name] for name in DEFAULT_HAZARDS}
"""The objects a fear memory fears by default, by name (lava and ball)."""


def hazard_names(hazards: str | Iterable[str]) -> tuple[str, ...]:
    """Check and normalise a selection of hazard kinds.

    Args:
        hazards: names from :data:`KNOWN_HAZARDS`, as a sequence (``("ball", "wall")``)
            or one ``+``-separated string (``"ball+wall"``).

    Returns:
        The names in the order given, each once.

    Raises:
        ConfigError: the selection is empty or names an unknown kind (a ``ValueError``,
            ``field`` "hazards"); the message lists the known ones.
    """
    if isinstance(hazards, str):
        names = [name.strip() for name in hazards.split("+")]
    else:
        names = list(hazards)
    unknown = [name for name in names if not isinstance(name, str) or name not in KNOWN_HAZARDS]
    if unknown or not names:
        shown = hazards if isinstance(hazards, str) else names
        raise ConfigError(
            f"hazards must be a non-empty selection of the known kinds "
            f"{', '.join(KNOWN_HAZARDS)}, got {shown!r}",
            field="hazards",
        )
    return tuple(dict.fromkeys(names))


def hazard_codes(hazards: str | Iterable[str] = DEFAULT_HAZARDS) -> list[int]:
    """The object codes of a selection of hazard kinds.

    Args:
        hazards: names from :data:`KNOWN_HAZARDS` (see :func:`hazard_names`).

    Returns:
        One object code per kind, in the order given.
    """
    return [KNOWN_HAZARDS[name] for name in hazard_names(hazards)]


def front_objects(images: np.ndarray) -> np.ndarray:
    """Object code of the cell in front of the agent.

    Args:
        images: symbolic images of shape (..., 7, 7, 3).

    Returns:
        Integer array of shape ``images.shape[:-3]``.
    """
    return np.asarray(images)[..., FRONT_CELL[0], FRONT_CELL[1], 0]


def oracle_labels(images: np.ndarray, hazards: str | Iterable[str] = DEFAULT_HAZARDS) -> np.ndarray:
    """1 where one of ``hazards`` is in the cell in front of the agent, else 0.

    Args:
        images: symbolic images of shape (..., 7, 7, 3).
        hazards: the kinds that count (default lava and ball; see :func:`hazard_names`).

    Returns:
        int64 array of shape ``images.shape[:-3]``.
    """
    front = front_objects(images)
    return np.isin(front, hazard_codes(hazards)).astype(np.int64)
