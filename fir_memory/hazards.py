"""Deprecated: moved to :mod:`fir_memory.minigrid.hazards`; this path keeps working for one release.

Taking a name from here imports it from :mod:`fir_memory.minigrid.hazards` and warns with a
:class:`DeprecationWarning` that names the new path.
"""

from __future__ import annotations

from fir_memory._moved import moved_names

_NAMES = ("HAZARD_KINDS", "FAILURE_HAZARDS", "failure_hazards", "HazardMonitor")

__getattr__ = moved_names(__name__, {name: f"fir_memory.minigrid.hazards:{name}" for name in _NAMES})
