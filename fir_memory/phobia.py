"""Deprecated: the phobia data moved; this path keeps working for one release, with a warning.

The dataset type and its labels (``PhobiaDataset``, ``AVOID``, ``OTHER``,
``MAX_LOAD_BYTES``) are in :mod:`fir_memory.dataset`, which needs no MiniGrid; the
MiniGrid collection (``collect``, ``collect_with_heldout``, ``labelled``,
``TRANSFER_ENVS``, ``HELDOUT_SEED_OFFSET``) is in :mod:`fir_memory.minigrid.collection`.
Taking a name from here imports it from its new home and warns with a
:class:`DeprecationWarning` that names that home.
"""

from __future__ import annotations

from fir_memory._moved import moved_names

_DATASET = ("AVOID", "OTHER", "MAX_LOAD_BYTES", "PhobiaDataset")
_COLLECTION = ("TRANSFER_ENVS", "HELDOUT_SEED_OFFSET", "collect", "collect_with_heldout", "labelled")

__getattr__ = moved_names(
    __name__,
    {name: f"fir_memory.dataset:{name}" for name in _DATASET}
    | {name: f"fir_memory.minigrid.collection:{name}" for name in _COLLECTION},
)
