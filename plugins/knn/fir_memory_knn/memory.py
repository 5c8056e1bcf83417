"""The kNN fear memory: a kernel-weighted vote of the k nearest stored examples.

Fitting stores the encoded examples. The fear of an observation is

    fear(q) = sum_i w_i * y_i / sum_i w_i     over its k nearest stored examples i,

with y_i = 1 for avoid and 0 for other, and w_i the kernel of the distance d_i:

- "inverse" (default): w = 1 / (d + delta), the kernel of Neural Episodic Control
  (Pritzel et al. 2017); an exact match all but decides the vote;
- "uniform": w = 1, a plain majority vote;
- "gaussian": w = exp(-d / bandwidth).

Distances are squared Euclidean ("l2") or cosine distance 1 - cos, found by an
exact search (:mod:`fir_memory_knn.search`). With the default binary one-hot
MiniGrid features and "l2" the examples are stored bit-packed (1/32 of float32)
and searched by Hamming distance, which for 0/1 vectors is the squared Euclidean
distance; any other encoder or metric stores float32 rows. Either way a call is
one batched product per block of stored rows and one top-k, never a loop over
queries.

Appending (:meth:`fir_memory.FearMemory.append`) adds rows to the stored ones in
amortised O(1) per example (:mod:`fir_memory.growable`) and extends the search
index in place with the new rows only, so a memory that keeps learning while an
agent trains never rebuilds; the result is bit for bit the memory that writing
all the examples at once would give.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch
from torch import Tensor

from fir_memory import FearMemory, MemoryConfig
from fir_memory.config import require
from fir_memory.growable import append_rows
from fir_memory.memory import Examples
from fir_memory_knn.search import BinaryIndex, DenseIndex, unpack_bits

SMALL = 8192
"""Bit-packed memories up to this size keep a float copy of their rows for small batches."""
SMALL_WORK = 1 << 18
"""Batches with queries x stored rows up to this are searched through the float copy."""


@dataclass
class KNNConfig(MemoryConfig):
    """Settings of the kNN memory."""

    k: int = 5
    """Neighbours that vote."""
    kernel: Literal["inverse", "uniform", "gaussian"] = "inverse"
    """Weight of a neighbour by its distance d: 1/(d+delta), 1, or exp(-d/bandwidth)."""
    metric: Literal["l2", "cosine"] = "l2"
    """Squared Euclidean distance, or cosine distance 1 - cos."""
    delta: float = 1e-3
    """The inverse kernel's offset: keeps an exact match's weight finite."""
    bandwidth: float = 1.0
    """The gaussian kernel's width, in units of the distance."""

    def validate(self) -> None:
        super().validate()
        require(self, "k", self.k >= 1, "a positive integer")
        require(self, "delta", self.delta > 0, "a positive number")
        require(self, "bandwidth", self.bandwidth > 0, "a positive number")


class KNNMemory(FearMemory[KNNConfig]):
    """Stores every example; fear is the kernel-weighted avoid share of the k nearest."""

    config_class = KNNConfig

    def build(self, feature_dim: int) -> None:
        # Binary storage (packed, popcounts) or float storage (keys); the other stays empty.
        self.register_buffer("packed", torch.zeros(0, (feature_dim + 7) // 8, dtype=torch.uint8))
        self.register_buffer("popcounts", torch.zeros(0, dtype=torch.int32))
        self.register_buffer("keys", torch.zeros(0, feature_dim))
        self.register_buffer("values", torch.zeros(0))
        self._index: tuple[tuple[int, int, int], BinaryIndex | DenseIndex, DenseIndex | None] | None = None

    @property
    def binary(self) -> bool:
        """Whether examples are stored bit-packed and searched by Hamming distance."""
        return self.encoder.binary and self.config.metric == "l2"

    def write_features(self, examples: Examples) -> None:
        if self.binary:
            index = BinaryIndex.from_features(examples.features)
            self.packed, self.popcounts = index.packed, index.popcounts
        else:
            self.keys = examples.features.clone()
        self.values = examples.labels.to(torch.float32)
        self._index = None

    def append_features(self, examples: Examples) -> None:
        # The stored rows grow in place (capacity doubling); a search index built for the
        # rows before the append is extended with the new rows rather than dropped.
        cached = self._index if self._index is not None and self._index[0] == self._stamp() else None
        if self.binary:
            rows = BinaryIndex.from_features(examples.features)
            append_rows(self, "packed", rows.packed)
            append_rows(self, "popcounts", rows.popcounts)
        else:
            append_rows(self, "keys", examples.features)
        append_rows(self, "values", examples.labels.to(torch.float32))
        self._index = None
        if cached is None:
            return
        _, index, copy = cached
        if isinstance(index, BinaryIndex):
            index.extend(self.packed, self.popcounts)
            if copy is not None and len(self.packed) <= SMALL:
                copy.extend(examples.features)
            else:
                copy = None
        else:
            index.extend(examples.features, keys=self.keys)
        self._index = (self._stamp(), index, copy)

    def stored_count(self) -> int:
        return self.values.shape[0]

    def fit_features(self, train: Examples, heldout: Examples) -> None:
        self.write_features(train)
        self.fit_details["stored"] = len(train)
        self.fit_details["storage"] = "bit-packed" if self.binary else "float32"

    def index(self, batch: int = 1) -> BinaryIndex | DenseIndex:
        """The search structure over the stored examples for a batch of ``batch`` queries.

        Rebuilt when the examples change. A small bit-packed memory also keeps a float
        copy of its rows (at most SMALL x F floats, not saved) and searches small
        batches through it: the same exact distances in fewer operations, which is what
        counts on every environment step; large batches go through the bit-packed rows.
        """
        stamp = self._stamp()
        if self._index is None or self._index[0] != stamp:
            copy = None
            if not self.binary:
                index: BinaryIndex | DenseIndex = DenseIndex(self.keys, self.config.metric)
            else:
                index = BinaryIndex(self.packed, self.popcounts)
                if len(self.packed) <= SMALL:
                    copy = DenseIndex(unpack_bits(self.packed)[:, : self.encoder.feature_dim].float())
            self._index = (stamp, index, copy)
        _, index, copy = self._index
        if copy is not None and batch * copy.keys.shape[0] <= SMALL_WORK:
            return copy
        return index

    def _stamp(self) -> tuple[int, int, int]:
        # Which rows an index was built for. Writes and loads replace the stored tensors
        # (a new address: the cached index keeps the old ones alive); appends keep the
        # address of a storage with room to spare but change the number of rows, and never
        # touch rows already stored. So address and length identify the rows.
        return (self.packed.data_ptr(), self.keys.data_ptr(), self.values.shape[0])

    def neighbours(self, features: Tensor, k: int | None = None) -> tuple[Tensor, Tensor]:
        """Distances and indices (B, k) of the k nearest stored examples of encoded features (B, F)."""
        return self.index(features.shape[0]).search(features, self.config.k if k is None else k)

    def kneighbors(self, obs: Any, k: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Distances and indices of the k nearest stored examples of observations, nearest first."""
        batch, _ = self.encoder.batch(obs)
        with torch.inference_mode():
            distance, index = self.neighbours(self.encoder.encode(batch).to(self.device), k)
        return distance.cpu().numpy(), index.cpu().numpy()

    def score(self, features: Tensor) -> Tensor:
        distance, index = self.neighbours(features)
        if self.config.kernel == "inverse":
            weights = distance.add_(self.config.delta).reciprocal_()
        elif self.config.kernel == "gaussian":
            weights = distance.div_(-self.config.bandwidth).exp_()
        else:
            return self.values[index].mean(dim=1)
        return (weights * self.values[index]).sum(dim=1) / weights.sum(dim=1).clamp_min_(1e-30)
