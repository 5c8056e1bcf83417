"""Shared fixtures: the reference vectors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

REFERENCE = Path(__file__).parent / "data" / "hopfield_reference.npz"


@pytest.fixture(scope="session")
def reference() -> tuple[list[dict], dict[str, np.ndarray]]:
    """The manifest and arrays of ``hopfield_reference.npz``."""
    with np.load(REFERENCE, allow_pickle=False) as archive:
        arrays = {key: archive[key] for key in archive.files}
    return json.loads(str(arrays.pop("manifest"))), arrays
