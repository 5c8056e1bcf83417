"""Deprecated: moved to :mod:`fir_memory.minigrid.oracle`; this path keeps working for one release.

Taking a name from here imports it from :mod:`fir_memory.minigrid.oracle` and warns with a
:class:`DeprecationWarning` that names the new path. The backend's registry name,
``oracle``, and the checkpoints saved under it are unchanged.
"""

from __future__ import annotations

from fir_memory._moved import moved_names

__getattr__ = moved_names(
    __name__, {name: f"fir_memory.minigrid.oracle:{name}" for name in ("OracleConfig", "OracleMemory")}
)
