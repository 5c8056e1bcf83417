"""The kNN fear memory: a kernel-weighted vote of the k nearest stored examples.

Fitting stores the encoded examples. The fear of an observation is

    fear(q) = sum_i w_i * y_i / sum_i w_i     over its k nearest stored examples i,

with y_i = 1 for avoid and 0 for other, and w_i the kernel of the distance d_i:

- "inverse" (default): w = 1 / (d + delta), the kernel of Neural Episodic Control
  (Pritzel et al. 2017); an exact match all but decides the vote;
- "uniform": w = 1, a plain majority vote;
- "gaussian": w = exp(-d / bandwidth).

Distances are squared Euclidean ("l2", which for the binary one-hot features is
the Hamming distance) or cosine distance 1 - cos. One matrix product gives the
distances of the whole batch to every stored example, then one top-k.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor

from fir_memory import FearMemory, MemoryConfig
from fir_memory.config import require
from fir_memory.memory import Examples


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
        self.register_buffer("keys", torch.zeros(0, feature_dim))
        self.register_buffer("key_norms", torch.zeros(0))
        self.register_buffer("values", torch.zeros(0))

    def fit_features(self, train: Examples, heldout: Examples) -> None:
        keys = train.features
        if self.config.metric == "cosine":
            keys = torch.nn.functional.normalize(keys, dim=1)
        self.keys = keys.clone()
        self.key_norms = (keys * keys).sum(dim=1)
        self.values = train.labels.to(keys.dtype)
        return None

    def distances(self, features: Tensor) -> Tensor:
        """Distance of every query (B, F) to every stored key: (B, N)."""
        if self.config.metric == "cosine":
            queries = torch.nn.functional.normalize(features, dim=1)
            return 1.0 - queries @ self.keys.T
        query_norms = (features * features).sum(dim=1, keepdim=True)
        squared = query_norms - 2.0 * (features @ self.keys.T) + self.key_norms
        return squared.clamp_min_(0.0)

    def score(self, features: Tensor) -> Tensor:
        k = min(self.config.k, len(self.values))
        nearest, index = torch.topk(self.distances(features), k, dim=1, largest=False)
        if self.config.kernel == "inverse":
            weights = 1.0 / (nearest + self.config.delta)
        elif self.config.kernel == "gaussian":
            weights = torch.exp(-nearest / self.config.bandwidth)
        else:
            weights = torch.ones_like(nearest)
        return (weights * self.values[index]).sum(dim=1) / weights.sum(dim=1).clamp_min(1e-12)
