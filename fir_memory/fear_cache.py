"""The fear of observations already scored, looked up by their bytes.

MiniGrid's egocentric views repeat: an agent in a small room sees a few hundred
distinct 7 x 7 views, over and over, for the whole of training. A memory keeps
the fear it scored for each view it has seen, keyed by the bytes its encoder
reads, so that a vector step whose views were all seen before costs a few dict
lookups instead of the memory's torch calls, which run with cold caches between
the policy's and the environments' work.

A cached fear is the value scored when the view was first seen. A learned
backend's fear of a view can differ in its last float bits with the other views
of its batch (matrix products block differently by batch size), so fear with the
cache can differ from fear without it by up to a few 1e-6; a run is still
reproducible, seed for seed. Memories that store exact values (kNN over one-hot
views, the oracle) give identical fear either way.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

DEFAULT_CAPACITY = 65_536
"""Views a memory's cache holds (a few MB of keys); when full it starts again, empty."""

LARGEST_CACHED_BATCH = 256
"""Batches up to this size (vector steps) go through the cache; larger ones (datasets) are scored."""


class FearCache:
    """Fear by observation key, for the views a memory has scored since it last changed.

    The memory clears it whenever its answer may change: ``fit``, ``write``,
    ``append``, ``clear``, ``load_state_dict``, a move or cast (``.to()``) and
    ``train()``/``eval()``. A backend whose fear changes in any other way (a
    method of its own that edits parameters in place) calls ``clear()`` itself.

    Args:
        capacity: the most views held; 0 turns the cache off.

    Attributes:
        hits: views answered from the cache since it was made (or :meth:`reset_counts`).
        misses: views scored by the memory.
    """

    def __init__(self, capacity: int = DEFAULT_CAPACITY) -> None:
        self.capacity = capacity
        self.hits = 0
        self.misses = 0
        self._fear: dict[bytes, float] = {}

    def __len__(self) -> int:
        return len(self._fear)

    @property
    def enabled(self) -> bool:
        """Whether the cache holds anything at all (capacity above 0)."""
        return self.capacity > 0

    @property
    def hit_rate(self) -> float:
        """Share of the views looked up that were answered from the cache (0.0 before any)."""
        looked_up = self.hits + self.misses
        return self.hits / looked_up if looked_up else 0.0

    def fear(self, keys: Sequence[bytes], score_rows: Callable[[list[int]], np.ndarray]) -> np.ndarray:
        """The fear of a batch of views: cached ones looked up, the others scored in one call.

        Args:
            keys: one key per view of the batch.
            score_rows: scores the views at the given positions of the batch, (len(rows),) float32.

        Returns:
            (len(keys),) float32 fear.
        """
        known = [self._fear.get(key) for key in keys]
        if None in known:
            rows = [row for row, value in enumerate(known) if value is None]
            fresh = score_rows(rows).tolist()
            if len(self._fear) + len(rows) > self.capacity:
                self._fear.clear()
            for row, value in zip(rows, fresh, strict=True):
                known[row] = value
                if self.capacity:
                    self._fear[keys[row]] = value
            self.misses += len(rows)
            self.hits += len(keys) - len(rows)
        else:
            self.hits += len(keys)
        return np.array(known, dtype=np.float32)

    def clear(self) -> None:
        """Forget every cached fear (the memory has changed)."""
        self._fear.clear()

    def reset_counts(self) -> None:
        """Start counting hits and misses afresh."""
        self.hits = self.misses = 0
