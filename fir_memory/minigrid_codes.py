"""Deprecated: moved to :mod:`fir_memory.minigrid.codes`; this path keeps working for one release.

Taking a name from here imports it from :mod:`fir_memory.minigrid.codes` and warns with a
:class:`DeprecationWarning` that names the new path.
"""

from __future__ import annotations

from fir_memory._moved import moved_names

_NAMES = (
    "VIEW_SIZE",
    "CHANNELS",
    "NUM_OBJECTS",
    "NUM_COLORS",
    "NUM_STATES",
    "AGENT_CELL",
    "FRONT_CELL",
    "UNSEEN",
    "WALL",
    "BALL",
    "LAVA",
    "KNOWN_HAZARDS",
    "DEFAULT_HAZARDS",
    "HAZARD_OBJECTS",
    "hazard_names",
    "hazard_codes",
    "front_objects",
    "oracle_labels",
)

__getattr__ = moved_names(__name__, {name: f"fir_memory.minigrid.codes:{name}" for name in _NAMES})
