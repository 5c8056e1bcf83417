"""The kernel apart from MiniGrid: what runs without it, and the old paths of the MiniGrid modules.

The dataset type and its labels (:mod:`fir_memory.dataset`) and ``import
fir_memory`` itself load neither gymnasium nor MiniGrid; everything that knows
MiniGrid lives in :mod:`fir_memory.minigrid`. The modules it came from keep
serving their names for one release, each with a :class:`DeprecationWarning`
that names the new path.
"""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
import textwrap
import warnings

import numpy as np
import pytest

import fir_memory
from fir_memory.registry import list_backends, name_of

CODES = (
    "VIEW_SIZE CHANNELS NUM_OBJECTS NUM_COLORS NUM_STATES AGENT_CELL FRONT_CELL UNSEEN WALL BALL LAVA "
    "KNOWN_HAZARDS DEFAULT_HAZARDS HAZARD_OBJECTS hazard_names hazard_codes front_objects oracle_labels"
).split()
MOVED = (
    [("fir_memory.phobia", name, "fir_memory.dataset") for name in ("AVOID", "OTHER", "MAX_LOAD_BYTES")]
    + [("fir_memory.phobia", "PhobiaDataset", "fir_memory.dataset")]
    + [
        ("fir_memory.phobia", name, "fir_memory.minigrid.collection")
        for name in ("TRANSFER_ENVS", "HELDOUT_SEED_OFFSET", "collect", "collect_with_heldout", "labelled")
    ]
    + [("fir_memory.minigrid_codes", name, "fir_memory.minigrid.codes") for name in CODES]
    + [
        ("fir_memory.hazards", name, "fir_memory.minigrid.hazards")
        for name in ("HAZARD_KINDS", "FAILURE_HAZARDS", "failure_hazards", "HazardMonitor")
    ]
    + [("fir_memory.oracle", name, "fir_memory.minigrid.oracle") for name in ("OracleConfig", "OracleMemory")]
    + [("fir_memory.encoders", "MiniGridEncoder", "fir_memory.minigrid.encoder")]
)
"""Every public name of the modules as they were before the move: (old module, name, new module)."""


@pytest.mark.parametrize(("old", "name", "new"), MOVED, ids=[f"{old}.{name}" for old, name, _ in MOVED])
def test_an_old_path_serves_the_same_object_and_warns_with_the_new_path(old, name, new):
    module = importlib.import_module(old)
    with pytest.warns(
        DeprecationWarning, match=re.escape(f"{old}.{name} has moved: import {name} from {new}")
    ):
        value = getattr(module, name)
    assert value is getattr(importlib.import_module(new), name)


def test_from_import_of_an_old_path_warns_where_the_import_stands():
    with pytest.warns(DeprecationWarning, match="fir_memory.minigrid.collection") as caught:
        from fir_memory.phobia import collect
    assert caught[0].filename == __file__
    assert collect is fir_memory.minigrid.collection.collect


def test_an_unknown_name_of_an_old_path_is_an_attribute_error_without_a_warning():
    import fir_memory.phobia

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(AttributeError, match="fir_memory.phobia.*no_such_name"):
            fir_memory.phobia.no_such_name  # noqa: B018


def test_the_encoders_module_keeps_the_kernels_encoders_without_a_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        from fir_memory.encoders import Encoder, VectorEncoder, make_encoder
        from fir_memory.minigrid.encoder import MiniGridEncoder

        minigrid = make_encoder(fir_memory.MemoryConfig(encoder="minigrid", focus_sigma=1.0))
        vector = make_encoder(fir_memory.MemoryConfig(encoder="vector"))
    assert type(minigrid) is MiniGridEncoder and minigrid.focus_sigma == 1.0
    assert type(vector) is VectorEncoder and isinstance(minigrid, Encoder)


def test_the_oracles_entry_point_names_its_new_home_and_finds_its_name():
    from fir_memory.minigrid.oracle import OracleMemory

    record = next(info for info in list_backends() if info.name == "oracle")
    assert record.value == "fir_memory.minigrid.oracle:OracleMemory"
    assert name_of(OracleMemory) == "oracle"  # saved checkpoints record the name "oracle"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        memory = fir_memory.create("oracle")
    assert type(memory) is OracleMemory


def test_an_oracle_made_without_the_registry_round_trips_through_a_checkpoint(tmp_path):
    from fir_memory.minigrid.oracle import OracleMemory

    memory = OracleMemory()
    memory.save(tmp_path / "oracle.safetensors")
    loaded = fir_memory.load(tmp_path / "oracle.safetensors")
    assert type(loaded) is OracleMemory and loaded.name == "oracle"
    views = np.zeros((2, 7, 7, 3), dtype=np.uint8)
    views[1, 3, 5, 0] = 9  # lava in front
    np.testing.assert_array_equal(loaded.fear(views), [0.0, 1.0])


def run_isolated(code: str) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in a fresh interpreter with DeprecationWarnings raised as errors."""
    return subprocess.run(
        [sys.executable, "-W", "error::DeprecationWarning", "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_the_kernel_imports_neither_gymnasium_nor_minigrid():
    # Any fir_memory module runs the package's __init__ first: together, they load what each loads.
    done = run_isolated(
        """
        import sys
        import fir_memory, fir_memory.backend, fir_memory.dataset, fir_memory.encoders
        loaded = ("gymnasium", "minigrid", "fir_memory.minigrid")
        print(sorted(name for name in loaded if name in sys.modules))
        """
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_a_vector_memory_fits_saves_and_loads_where_neither_gymnasium_nor_minigrid_can_be_imported():
    done = run_isolated(
        """
        import sys
        sys.modules["gymnasium"] = sys.modules["minigrid"] = None  # any import of them fails
        import os, tempfile
        import numpy as np, torch
        import fir_memory
        from fir_memory.backend import FearMemory, MemoryConfig
        from fir_memory.dataset import AVOID, OTHER, PhobiaDataset

        class Centroid(FearMemory[MemoryConfig]):
            config_class = MemoryConfig

            def build(self, feature_dim):
                self.register_buffer("centroids", torch.zeros(2, feature_dim))

            def write_features(self, examples):
                x, y = examples.features, examples.labels
                self.centroids = torch.stack([x[y == c].mean(0) for c in (OTHER, AVOID)])

            def score(self, features):
                return torch.cdist(features, self.centroids).argmin(dim=1).float()

        fir_memory.register_backend("centroid", Centroid)
        obs = np.array([[0.0, 0.1], [0.1, 0.0], [1.0, 0.9], [0.9, 1.0]], dtype=np.float32)
        data = PhobiaDataset(obs, np.array([OTHER, OTHER, AVOID, AVOID]))
        memory = fir_memory.create("centroid", encoder="vector")
        memory.fit(data, seed=0)
        path = os.path.join(tempfile.mkdtemp(), "centroid.safetensors")
        memory.save(path)
        print(fir_memory.load(path).fear(obs).tolist())
        """
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[0.0, 0.0, 1.0, 1.0]"
