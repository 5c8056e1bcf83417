"""fit runs torch and numpy's BLAS on one thread by default, on ``threads`` if given, and restores them."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from threadpoolctl import threadpool_info, threadpool_limits

from fir_memory import PhobiaDataset
from fir_memory.backend import Examples, FearMemory, MemoryConfig
from fir_memory.errors import InvalidArgumentError


def _blas_threads() -> list[int]:
    return [info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas"]


class Recording(FearMemory[MemoryConfig]):
    """A memory of the mean avoid example that records the threads its fit ran on (or raises)."""

    config_class = MemoryConfig
    fail = False

    def build(self, feature_dim: int) -> None:
        self.register_buffer("mean", torch.zeros(feature_dim))

    def write_features(self, examples: Examples) -> None:
        self.seen = (torch.get_num_threads(), _blas_threads())
        if self.fail:
            raise RuntimeError("the fit broke")
        self.mean = examples.features[examples.labels == 1].mean(0)

    def score(self, features: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(features @ self.mean - 0.5 * self.mean @ self.mean)


@pytest.fixture
def data() -> PhobiaDataset:
    rng = np.random.default_rng(0)
    return PhobiaDataset(rng.normal(size=(12, 3)).astype(np.float32), np.arange(12) % 2)


@pytest.fixture
def caller_threads():
    """The caller runs torch and numpy's BLAS on 3 threads (neither one nor the default)."""
    before = torch.get_num_threads()
    torch.set_num_threads(3)
    try:
        with threadpool_limits(3, user_api="blas"):
            yield 3
    finally:
        torch.set_num_threads(before)


def _memory() -> Recording:
    return Recording(MemoryConfig(encoder="vector"))


def test_fit_runs_on_one_thread_by_default_and_restores_the_callers_count(data, caller_threads):
    memory = _memory()
    memory.fit(data)
    assert memory.seen[0] == 1 and all(count == 1 for count in memory.seen[1])
    assert torch.get_num_threads() == caller_threads
    assert all(count == caller_threads for count in _blas_threads())


def test_fit_honours_an_explicit_thread_count(data, caller_threads):
    memory = _memory()
    memory.fit(data, threads=2)
    assert memory.seen[0] == 2 and all(count == 2 for count in memory.seen[1])
    assert torch.get_num_threads() == caller_threads
    assert all(count == caller_threads for count in _blas_threads())


def test_fit_with_threads_none_leaves_the_callers_settings(data, caller_threads):
    memory = _memory()
    memory.fit(data, threads=None)
    assert memory.seen[0] == caller_threads and all(count == caller_threads for count in memory.seen[1])


def test_fit_restores_the_callers_threads_when_it_raises(data, caller_threads):
    memory = _memory()
    memory.fail = True
    with pytest.raises(RuntimeError, match="the fit broke"):
        memory.fit(data)
    assert memory.seen[0] == 1
    assert torch.get_num_threads() == caller_threads
    assert all(count == caller_threads for count in _blas_threads())


@pytest.mark.parametrize("threads", [0, -1, 1.5, True, "2"])
def test_fit_refuses_a_thread_count_that_is_not_a_count(data, threads, caller_threads):
    with pytest.raises(InvalidArgumentError, match="threads"):
        _memory().fit(data, threads=threads)
    assert torch.get_num_threads() == caller_threads
