"""Checkpoints written before the backend kit still load, and give the fear they gave then."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import fir_memory

DATA = Path(__file__).parent / "data" / "checkpoints-v2"
EXPECTED = json.loads((DATA / "fear.json").read_text())["fear"]
BACKENDS = {"knn": "knn", "knn-vector": "knn", "knn-vector-raw": "knn", "hopfield": "hopfield"}
BACKENDS |= {"nam": "nam", "ntm": "ntm", "oracle": "oracle"}
ATOL = 1e-6
"""How far the fear may be from the recorded one: float32 rounding, a few ulps of values in
[0, 1] (one ulp below 1 is 6e-8). The recorded fear was computed on one CPU; others round
float32 sums otherwise (AVX2 against AVX-512 kernels: the Hopfield fear differs by 2.4e-7 on
an AMD EPYC), the NTM reads and the binary kNN votes go through numpy on the CPU now where the
recorded fear came from torch (see the plugins' CHANGELOGs). A real change of a backend's
arithmetic or of the checkpoint format moves the fear by far more."""
TIES_RANKED_SINCE = {"knn"}
"""Memories whose neighbours at an equal distance are ranked otherwise than when the fear was
recorded (the earlier-stored first now): their fear may differ where the k-th and the next
neighbour are equally near, and nowhere else."""


@pytest.fixture(scope="module")
def probes() -> dict[str, np.ndarray]:
    with np.load(DATA / "probes.npz") as archive:
        return {key: archive[key] for key in archive.files}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_an_old_checkpoint_loads_and_gives_the_same_fear(name, probes):
    memory = fir_memory.load(DATA / f"{name}.safetensors")
    assert memory.name == BACKENDS[name] and memory.fitted
    obs = probes["vector" if "vector" in name else "minigrid"]
    expected = np.asarray(EXPECTED[name], dtype=np.float32)
    fear = memory.fear(obs)
    if name in TIES_RANKED_SINCE:
        k = memory.config.k
        distance, _ = memory.kneighbors(obs, k=k + 1)
        tied = distance[:, k - 1] == distance[:, k]
        assert 0 < tied.sum() < len(tied)
        fear, expected = fear[~tied], expected[~tied]
    np.testing.assert_allclose(fear, expected, rtol=0, atol=ATOL)


def test_an_old_raw_vector_checkpoint_says_so_in_its_config():
    raw = fir_memory.load(DATA / "knn-vector-raw.safetensors")
    assert raw.encoder.standardize is False and raw.config.standardize is False
    standardised = fir_memory.load(DATA / "knn-vector.safetensors")
    assert standardised.encoder.standardize is True and standardised.config.standardize is True
