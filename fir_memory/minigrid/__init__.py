"""Everything of fir-memory that knows MiniGrid, in one place.

The kernel (:mod:`fir_memory`: the memory interface, the registry, checkpoints,
:class:`~fir_memory.dataset.PhobiaDataset`, the vector encoder) works on any
observations and needs no MiniGrid; this sub-package holds what is made for
MiniGrid's symbolic view (7, 7, 3):

- :mod:`fir_memory.minigrid.collection`: the phobia data, :func:`collect` (Empty
  rooms with hazards placed into them), :func:`collect_with_heldout` and
  :func:`labelled` (any MiniGrid environment, labelled alike);
- :mod:`fir_memory.minigrid.codes`: the facts of the symbolic view (object codes,
  the cell in front of the agent, the hazard kinds and their labels);
- :mod:`fir_memory.minigrid.hazards`: which hazards end an episode where, and
  :class:`HazardMonitor`, which reports each contact in ``info``;
- :mod:`fir_memory.minigrid.encoder`: :class:`MiniGridEncoder`, the one-hot of the
  view that ``encoder="minigrid"`` selects;
- :mod:`fir_memory.minigrid.oracle`: the ``oracle`` backend, fear exactly when a
  hazard is in front.

Example::

    import fir_memory
    from fir_memory.minigrid import collect_with_heldout

    train, heldout = collect_with_heldout(64, seed=0)
    memory = fir_memory.create("oracle")
"""

from __future__ import annotations

from fir_memory.minigrid.collection import (
    HELDOUT_SEED_OFFSET,
    TRANSFER_ENVS,
    collect,
    collect_with_heldout,
    labelled,
)
from fir_memory.minigrid.encoder import MiniGridEncoder
from fir_memory.minigrid.hazards import FAILURE_HAZARDS, HAZARD_KINDS, HazardMonitor, failure_hazards
from fir_memory.minigrid.oracle import OracleConfig, OracleMemory

__all__ = [
    "FAILURE_HAZARDS",
    "HAZARD_KINDS",
    "HELDOUT_SEED_OFFSET",
    "TRANSFER_ENVS",
    "HazardMonitor",
    "MiniGridEncoder",
    "OracleConfig",
    "OracleMemory",
    "collect",
    "collect_with_heldout",
    "failure_hazards",
    "labelled",
]
