"""check_backend: a backend that keeps the contract passes; one that breaks a point fails naming it.

Each throwaway backend below is a small centroid memory with one bug of the kind
a backend author makes, and each bug breaks exactly one contract point.
"""

from __future__ import annotations

import random
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
import torch

import fir_memory
from fir_memory.backend import Examples, FearMemory, MemoryConfig, require
from fir_memory.testing import CONTRACT_POINTS, ContractError, check_backend

FOCUS = {"focus_sigma": 1.0}  # the centroid memory needs the focus to beat chance clearly


@dataclass
class CentroidConfig(MemoryConfig):
    temperature: float = 1.0
    """Softness of the choice between the two class centroids."""

    def validate(self) -> None:
        super().validate()
        require(self, "temperature", self.temperature > 0, "a positive number")


class Centroid(FearMemory[CentroidConfig]):
    """Fear from the distances to the mean avoid and the mean other example: keeps the contract."""

    config_class = CentroidConfig

    def build(self, feature_dim: int) -> None:
        self.register_buffer("centroids", torch.zeros(2, feature_dim))

    def write_features(self, examples: Examples) -> None:
        x, y = examples.features, examples.labels
        self.centroids = torch.stack([x[y == c].mean(0) for c in (0, 1)])

    def logits(self, features: torch.Tensor) -> torch.Tensor:
        return -(torch.cdist(features, self.centroids) ** 2) / self.config.temperature

    def score(self, features: torch.Tensor) -> torch.Tensor:
        return self.logits(features).softmax(dim=1)[:, 1]


class AppendingCentroid(Centroid):
    """The centroid memory that also appends: it keeps each class's sum and count (keeps the contract)."""

    def build(self, feature_dim: int) -> None:
        super().build(feature_dim)
        self.register_buffer("sums", torch.zeros(2, feature_dim))
        self.register_buffer("counts", torch.zeros(2))

    def write_features(self, examples: Examples) -> None:
        self.sums = torch.zeros_like(self.sums)
        self.counts = torch.zeros_like(self.counts)
        self.add(examples)

    def append_features(self, examples: Examples) -> None:
        self.add(examples)

    def add(self, examples: Examples) -> None:
        x, y = examples.features, examples.labels
        self.sums = self.sums + torch.stack([x[y == c].sum(0) for c in (0, 1)])
        self.counts = self.counts + torch.bincount(y, minlength=2).to(self.counts.dtype)
        self.centroids = self.sums / self.counts.clamp(min=1)[:, None]

    def stored_count(self) -> int:
        return int(self.counts.sum())


# -- one bug each -----------------------------------------------------------------------------


@dataclass
class InvalidDefaultConfig(CentroidConfig):
    temperature: float = 0.0  # its own validation refuses its default


class InvalidDefault(Centroid):
    config_class = InvalidDefaultConfig


class DrawsAtCreation(Centroid):
    def __init__(self, config: Any = None) -> None:
        super().__init__(config)
        self.jitter = torch.nn.Parameter(torch.randn(1) * 0)  # torch's global RNG, outside build


class DrawsInFit(Centroid):
    def write_features(self, examples: Examples) -> None:
        np.random.shuffle(np.arange(len(examples)))  # numpy's global RNG
        super().write_features(examples)


class DrawsInFear(Centroid):
    def fear(self, obs: Any, **kwargs: Any) -> Any:
        random.random()  # Python's global RNG
        return super().fear(obs, **kwargs)


class DrawsInLoad(Centroid):
    def _load_from_state_dict(self, *args: Any, **kwargs: Any) -> None:
        np.random.rand()
        super()._load_from_state_dict(*args, **kwargs)


class ReportsADict(Centroid):
    def fit(self, data: Any, **kwargs: Any) -> Any:
        return super().fit(data, **kwargs).to_dict()


class Float64Fear(Centroid):
    def fear(self, obs: Any, **kwargs: Any) -> Any:
        values = super().fear(obs, **kwargs)
        return values.astype(np.float64) if isinstance(values, np.ndarray) else values


class UnclippedFear(Centroid):
    def fear(self, obs: Any, **kwargs: Any) -> Any:
        return super().fear(obs, **kwargs) * 2 - 0.5  # rescaled after the library's clip


class AlwaysABatch(Centroid):
    def fear(self, obs: Any, **kwargs: Any) -> Any:
        return self.fear_of(obs)  # an array for one view too


class FailsOnEmpty(Centroid):
    def score(self, features: torch.Tensor) -> torch.Tensor:
        logits = self.logits(features)
        logits = logits - logits.max()  # the max of nothing raises
        return logits.softmax(dim=1)[:, 1]


class SmoothsOverTheBatch(Centroid):
    def score(self, features: torch.Tensor) -> torch.Tensor:
        fear = super().score(features)
        smoothed = fear.clone()
        for row in range(1, len(fear)):  # treats the batch as a sequence of steps
            smoothed[row] = 0.5 * smoothed[row - 1] + 0.5 * fear[row]
        return smoothed


class UnseededNoise(Centroid):
    def write_features(self, examples: Examples) -> None:
        super().write_features(examples)
        generator = torch.Generator().manual_seed(time.perf_counter_ns())  # not the fit's seed
        self.centroids = self.centroids + 1e-2 * torch.randn(self.centroids.shape, generator=generator)


class ForgetsItsTemperature(Centroid):
    def write_features(self, examples: Examples) -> None:
        super().write_features(examples)
        self.learned_temperature = 3.0  # a plain attribute: not in the checkpoint

    def logits(self, features: torch.Tensor) -> torch.Tensor:
        return -(torch.cdist(features, self.centroids) ** 2) / getattr(self, "learned_temperature", 1.0)


class ChecksWithValueError(Centroid):
    def fear(self, obs: Any, **kwargs: Any) -> Any:
        if np.asarray(obs).shape[-3:] != (7, 7, 3):
            raise ValueError("expected MiniGrid views")  # not the library's ObservationError
        return super().fear(obs, **kwargs)


class SwapsTheClasses(Centroid):
    def write_features(self, examples: Examples) -> None:
        x, y = examples.features, examples.labels
        self.centroids = torch.stack([x[y == c].mean(0) for c in (1, 0)])


class DropsTheLastRow(AppendingCentroid):
    def append_features(self, examples: Examples) -> None:
        super().append_features(Examples(examples.features[:-1], examples.labels[:-1]))  # off by one


class CachesStaleCentroids(AppendingCentroid):
    def write_features(self, examples: Examples) -> None:
        super().write_features(examples)
        self.cached = None

    def _load_from_state_dict(self, *args: Any, **kwargs: Any) -> None:
        self.cached = None
        super()._load_from_state_dict(*args, **kwargs)

    def logits(self, features: torch.Tensor) -> torch.Tensor:
        if getattr(self, "cached", None) is None:
            self.cached = self.centroids.clone()  # an append does not drop it
        return -(torch.cdist(features, self.cached) ** 2) / self.config.temperature


class ClearsNothing(AppendingCentroid):
    def clear_features(self) -> None:
        pass  # the contents stay


class ClearSwapsTheClasses(AppendingCentroid):
    def clear_features(self) -> None:
        super().clear_features()
        self.order = (1, 0)  # rebuilt wrongly: the classes swap places after a clear

    def add(self, examples: Examples) -> None:
        if getattr(self, "order", (0, 1)) == (1, 0):
            examples = Examples(examples.features, 1 - examples.labels)
        super().add(examples)


BROKEN = [
    (InvalidDefault, "create", "raised ConfigError"),
    (DrawsAtCreation, "global RNG", "create changed the global RNG of torch"),
    (DrawsInFit, "global RNG", "fit changed the global RNG of numpy"),
    (DrawsInFear, "global RNG", "fear changed the global RNG of Python's random"),
    (DrawsInLoad, "global RNG", "fir_memory.load changed the global RNG of numpy"),
    (ReportsADict, "fit report", "not a FitReport"),
    (Float64Fear, "fear of a batch", "float64 array"),
    (UnclippedFear, "fear of a batch", "[0, 1]"),
    (AlwaysABatch, "one view", "not a float"),
    (FailsOnEmpty, "empty batch", "raised"),
    (SmoothsOverTheBatch, "batch order", "shuffling the batch"),
    (UnseededNoise, "same seed", "two fits with seed 0"),
    (ForgetsItsTemperature, "checkpoint", "fear differs"),
    (ChecksWithValueError, "bad input", "wrong shape raised ValueError"),
    (SwapsTheClasses, "better than chance", "balanced accuracy"),
    (DropsTheLastRow, "append", "appended in pieces took size from 128 to 140, not 144"),
    (CachesStaleCentroids, "append", "changed no fear"),
    (ClearsNothing, "clear", "size 128, not 0"),
    (ClearSwapsTheClasses, "clear", "balanced accuracy"),
]


def test_a_backend_that_keeps_the_contract_passes():
    check_backend(Centroid, **FOCUS)


def test_the_built_in_oracle_passes_by_name():
    check_backend("oracle")


def test_a_backend_that_appends_and_keeps_the_contract_passes():
    check_backend(AppendingCentroid, **FOCUS)
    check_backend(AppendingCentroid, encoder="vector")


def test_append_and_clear_are_skipped_for_a_backend_that_does_not_append():
    assert "append" in CONTRACT_POINTS and "clear" in CONTRACT_POINTS
    check_backend(Centroid, **FOCUS)  # append raises NotSupportedError: the two points do not apply


def test_every_point_is_broken_by_one_of_the_throwaway_backends():
    assert {point for _, point, _ in BROKEN} == set(CONTRACT_POINTS)


@pytest.mark.parametrize(("cls", "point", "phrase"), BROKEN, ids=[cls.__name__ for cls, _, _ in BROKEN])
def test_a_broken_point_fails_naming_it(cls, point, phrase):
    with pytest.raises(ContractError) as caught:
        check_backend(cls, **FOCUS)
    error = caught.value
    assert isinstance(error, AssertionError)
    assert error.point == point, str(error)
    assert repr(point) in str(error) and phrase in str(error)


def test_a_class_is_registered_for_the_check_only():
    before = {info.name for info in fir_memory.list_backends()}
    check_backend(Centroid, **FOCUS)
    assert {info.name for info in fir_memory.list_backends()} == before
    with pytest.raises(ContractError):
        check_backend(SwapsTheClasses, **FOCUS)
    assert {info.name for info in fir_memory.list_backends()} == before


def test_a_registered_class_is_checked_under_its_name():
    fir_memory.register_backend("test-centroid", Centroid, override=True)
    try:
        with pytest.raises(ContractError, match="'test-centroid' breaks") as caught:
            check_backend("test-centroid", min_balanced_accuracy=1.01, **FOCUS)
        assert caught.value.backend == "test-centroid"
    finally:
        fir_memory.registry.unregister_backend("test-centroid")


def test_vector_memories_are_checked_on_vectors():
    check_backend(Centroid, encoder="vector")


def test_what_is_not_a_backend_is_refused():
    with pytest.raises(TypeError):
        check_backend(dict)  # type: ignore[arg-type]
