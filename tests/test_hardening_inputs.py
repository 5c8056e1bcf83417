"""Bounded settings and inputs, and only library errors (issue 28, points 3 and 4).

Each test names the point of the issue it pins down; each fails without its fix (a raw
numpy or torch exception, a silent truncation, or an input accepted that should not be).
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
import zipfile

import numpy as np
import pytest
import torch

import fir_memory
from fir_memory.dataset import PhobiaDataset
from fir_memory.errors import (
    ArgumentTypeError,
    ConfigError,
    DataError,
    FirMemoryError,
    InvalidArgumentError,
    ObservationError,
)
from fir_memory.memory import Examples
from fir_memory.training import EpisodicConfig, train_episodes


@pytest.fixture(scope="module")
def knn(small_phobia):
    memory = fir_memory.create("knn")
    memory.fit(small_phobia)
    return memory


@pytest.fixture(scope="module")
def vector_knn():
    rng = np.random.default_rng(0)
    memory = fir_memory.create("knn", encoder="vector")
    memory.fit(PhobiaDataset(rng.random((16, 4)).astype(np.float32), np.array([0, 1] * 8)))
    return memory


# -- 4. learning rates and positive floats ---------------------------------------------------


@pytest.mark.parametrize(
    ("spec", "field", "value"),
    [
        ("hopfield", "learning_rate", 3e38),  # a raw RuntimeError from Adam today
        ("nam", "learning_rate", 1e30),  # fears 0.5 everywhere today
        ("ntm", "learning_rate", 1e30),
        ("nam", "calibration_learning_rate", 1e30),
        ("knn", "delta", 1e-45),  # > 0, but 0 in float32
        ("knn", "bandwidth", 1e-45),
        ("hopfield", "beta", 1e-45),
        ("nam", "scale", 1e-45),
        ("ntm", "max_strength", 1e-45),
        ("hopfield", "max_grad_norm", 1e-45),
        ("knn", "focus_sigma", 1e-45),
    ],
)
def test_4_float_fields_are_bounded_as_float32_sees_them(spec, field, value):
    with pytest.raises(ConfigError, match=field) as caught:
        fir_memory.create(spec, **{field: value})
    assert caught.value.field == field


def test_4_learning_rates_up_to_one_and_smallest_normals_are_still_taken():
    assert fir_memory.create("hopfield", learning_rate=1.0).config.learning_rate == 1.0
    assert fir_memory.create("knn", delta=1.2e-38).config.delta == 1.2e-38


def _examples(n: int = 16) -> Examples:
    rng = torch.Generator().manual_seed(0)
    return Examples(torch.rand(n, 3, generator=rng), torch.tensor([0, 1] * (n // 2)))


def test_4_a_fit_whose_fear_turns_nan_fails_naming_the_backend_and_the_learning_rate():
    weight = torch.nn.Parameter(torch.zeros(1))
    calls = []

    def forward(support_x, support_y, query_x):  # NaN from the fourth episode on
        calls.append(1)
        fear = torch.sigmoid(query_x.sum(dim=1) * weight)
        return fear * math.nan if len(calls) >= 4 else fear

    config = EpisodicConfig(encoder="vector", episodes=50, learning_rate=0.3)
    with pytest.raises(ConfigError, match=r"probe memory diverged at episode 4 of 50: its fear became NaN.*smaller one \(e.g. 0.03\)") as caught:
        train_episodes(forward, [weight], _examples(), _examples(0), config, name="probe")
    assert caught.value.field == "learning_rate"


def test_4_a_fit_whose_parameters_turn_nan_fails_even_if_its_fear_looks_finite():
    weight = torch.nn.Parameter(torch.zeros(1))
    calls = []

    def forward(support_x, support_y, query_x):
        calls.append(1)
        if len(calls) == 3:
            with torch.no_grad():
                weight.fill_(math.inf)
        return torch.sigmoid(query_x.sum(dim=1) * torch.nan_to_num(weight, posinf=0.0))

    config = EpisodicConfig(encoder="vector", episodes=20, eval_every=5, learning_rate=1e-3)
    with pytest.raises(ConfigError, match="parameters became NaN or infinite"):
        train_episodes(forward, [weight], _examples(), _examples(0), config, name="probe")


def test_4_a_real_backend_names_itself_when_its_training_diverges(small_phobia, monkeypatch):
    memory = fir_memory.create("hopfield", episodes=5)
    episode = memory.episode
    monkeypatch.setattr(memory, "episode", lambda *args: episode(*args) * math.nan)
    with pytest.raises(ConfigError, match="the hopfield memory diverged at episode 1"):
        memory.fit(small_phobia)


# -- 3. bounded settings -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [("reservoir", 10**10), ("far", 10**9), ("radius", 10**9)],  # 1.34 TiB and 137 GiB today
)
def test_3_experience_settings_bound_what_they_allocate(field, value):
    from fir_memory.forms.experience import ExperienceSettings

    values = {field: value, "far": max(value, 4)} if field == "radius" else {field: value}
    with pytest.raises(ConfigError, match=f"{field} must be at most") as caught:
        ExperienceSettings(**values)
    assert caught.value.field == field
    assert ExperienceSettings(reservoir=1_000_000, far=10_000).reservoir == 1_000_000
