"""The data the conformance check and the shared test fixtures fit on."""

from __future__ import annotations

import functools

import numpy as np

from fir_memory.dataset import PhobiaDataset
from fir_memory.minigrid.collection import collect_with_heldout
from fir_memory.registry import create

SHOTS_PER_CLASS = 64
"""Examples per class of the standard phobia data to fit on."""
HELDOUT_PER_CLASS = 256
"""Examples per class of its held-out set (fresh rooms)."""


def standard_phobia() -> tuple[PhobiaDataset, PhobiaDataset]:
    """The library's standard pair: 64 shots per class of Empty rooms, 256 per class of fresh rooms (seed 0).

    Collected once per process; each call returns its own copy, so that a test that
    changes the arrays changes them for nobody else.

    Returns:
        (fitting data, held-out data) of MiniGrid views (N, 7, 7, 3) uint8.
    """
    return tuple(_copy(data) for data in _collected())  # type: ignore[return-value]


def as_vectors(data: PhobiaDataset) -> PhobiaDataset:
    """The same examples as flat float32 vectors (N, 147), for memories with ``encoder="vector"``."""
    return PhobiaDataset(
        data.obs.reshape(len(data), -1).astype(np.float32), data.labels.copy(), dict(data.meta)
    )


@functools.lru_cache(maxsize=1)
def _collected() -> tuple[PhobiaDataset, PhobiaDataset]:
    return collect_with_heldout(SHOTS_PER_CLASS, heldout_per_class=HELDOUT_PER_CLASS, seed=0)


def _copy(data: PhobiaDataset) -> PhobiaDataset:
    return PhobiaDataset(data.obs.copy(), data.labels.copy(), dict(data.meta))


def cartpole_accuracies(
    backend: str, pairs: dict[int, tuple[PhobiaDataset, PhobiaDataset]], **config: object
) -> list[float]:
    """Held-out accuracy of a backend fitted on each seed's CartPole danger data (``encoder="vector"``).

    Args:
        backend: the registry name.
        pairs: per seed, (fit data, held-out data), as the ``cartpole_danger`` fixture gives them.
        config: further config fields.

    Returns:
        The accuracies, one per seed, each fit seeded with its seed.
    """
    accuracies = []
    for seed, (train, heldout) in pairs.items():
        memory = create(backend, encoder="vector", **config)
        accuracies.append(memory.fit(train, heldout=heldout, seed=seed).heldout_accuracy)
    return accuracies
