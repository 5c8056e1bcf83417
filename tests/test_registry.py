"""Registry behaviour, tested through real entry-point metadata on sys.path."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import uuid
from pathlib import Path

import numpy as np
import pytest

import fir_memory
from fir_memory import (
    BackendImportError,
    DuplicateBackendError,
    FearMemory,
    UnknownBackendError,
    create,
    list_backends,
    register_backend,
)
from fir_memory.registry import unregister_backend

MEMORY_SOURCE = """
import torch
from fir_memory import FearMemory

class {cls}(FearMemory):
    requires_fit = False

    def score(self, features):
        return torch.full((features.shape[0],), {value})
"""


def install_fake_plugin(
    root: Path, distribution: str, name: str, *, source: str | None = None, value: float = 0.25
) -> str:
    """Write a module and its dist-info (with an entry point) under ``root``; returns the module name."""
    module = f"fake_plugin_{uuid.uuid4().hex[:8]}"
    (root / f"{module}.py").write_text(source or MEMORY_SOURCE.format(cls="FakeMemory", value=value))
    info = root / f"{distribution.replace('-', '_')}-0.3.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {distribution}\nVersion: 0.3\n")
    (info / "entry_points.txt").write_text(f"[fir_memory.backends]\n{name} = {module}:FakeMemory\n")
    return module


@pytest.fixture
def plugin_root(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def test_installed_backends_are_listed_with_distribution_and_version():
    records = {info.name: info for info in list_backends()}
    assert records["knn"].distribution == "fir-memory-knn"
    assert records["knn"].value == "fir_memory_knn.memory:KNNMemory"
    assert records["oracle"].distribution == "fir-memory"
    assert records["oracle"].version == fir_memory.__version__


def test_a_plugin_on_sys_path_is_discovered_and_imported_only_when_asked(plugin_root):
    module = install_fake_plugin(plugin_root, "fir-memory-fake", "fake")
    other = install_fake_plugin(plugin_root, "fir-memory-other", "other")
    records = {info.name: info for info in list_backends()}
    assert records["fake"].distribution == "fir-memory-fake" and records["fake"].version == "0.3"
    assert module not in sys.modules and other not in sys.modules
    memory = create("fake")
    assert module in sys.modules and other not in sys.modules
    assert memory.name == "fake"
    assert memory.fear(np.ones((7, 7, 3), dtype=np.uint8)) == 0.25


def test_a_plugin_that_fails_to_import_is_named_and_the_others_keep_working(plugin_root):
    install_fake_plugin(
        plugin_root, "fir-memory-broken", "broken", source="raise RuntimeError('no GPU here')\n"
    )
    assert "broken" in {info.name for info in list_backends()}
    with pytest.raises(BackendImportError, match="'broken' from distribution fir-memory-broken.*no GPU here"):
        create("broken")
    assert create("knn").name == "knn"


def test_an_entry_point_that_is_not_a_memory_is_refused(plugin_root):
    install_fake_plugin(plugin_root, "fir-memory-odd", "odd", source="FakeMemory = 42\n")
    with pytest.raises(BackendImportError, match="not a FearMemory subclass"):
        create("odd")


def test_two_distributions_claiming_one_name_is_an_error_naming_both(plugin_root):
    install_fake_plugin(plugin_root, "fir-memory-alpha", "twin")
    install_fake_plugin(plugin_root, "fir-memory-beta", "twin")
    assert [info.distribution for info in list_backends() if info.name == "twin"] == [
        "fir-memory-alpha",
        "fir-memory-beta",
    ]
    with pytest.raises(DuplicateBackendError, match="fir-memory-alpha.*and fir-memory-beta"):
        create("twin")
    assert create("knn").name == "knn"


def test_an_unknown_name_suggests_the_close_match_and_lists_the_installed():
    with pytest.raises(UnknownBackendError) as caught:
        create("knnn")
    message = str(caught.value)
    assert "Did you mean 'knn'?" in message
    assert "Installed backends:" in message and "oracle" in message
    with pytest.raises(UnknownBackendError) as caught:
        create("zzzzzz")
    assert "Did you mean" not in str(caught.value)


class LocalMemory(FearMemory):
    requires_fit = False

    def score(self, features):
        return features[:, 0] * 0


def test_register_backend_works_as_a_call_and_as_a_decorator():
    try:
        register_backend("local-call", LocalMemory)

        @register_backend("local-decorated")
        class Decorated(LocalMemory):
            pass

        assert isinstance(create("local-call"), LocalMemory)
        assert isinstance(create("local-decorated"), Decorated)
        names = {info.name: info for info in list_backends()}
        assert names["local-call"].distribution is None
        assert names["local-call"].value.endswith(":LocalMemory")
    finally:
        unregister_backend("local-call")
        unregister_backend("local-decorated")


def test_an_in_process_duplicate_is_an_error_unless_overridden():
    class Other(LocalMemory):
        pass

    try:
        register_backend("local-dup", LocalMemory)
        register_backend("local-dup", LocalMemory)  # the same class again is harmless
        with pytest.raises(DuplicateBackendError, match="already registered.*override=True"):
            register_backend("local-dup", Other)
        register_backend("local-dup", Other, override=True)
        assert isinstance(create("local-dup"), Other)
        with pytest.raises(DuplicateBackendError, match="already installed by fir-memory-knn"):
            register_backend("knn", Other)
    finally:
        unregister_backend("local-dup")


def test_register_backend_checks_its_arguments():
    with pytest.raises(TypeError, match="FearMemory subclass"):
        register_backend("not-a-memory", dict)
    with pytest.raises(ValueError, match="lower-case"):
        register_backend("Bad Name", LocalMemory)


def test_a_separately_pip_installed_package_appears_in_the_cli(tmp_path):
    package = tmp_path / "src"
    (package / "thirdparty_fear").mkdir(parents=True)
    (package / "thirdparty_fear" / "__init__.py").write_text(
        MEMORY_SOURCE.format(cls="ThirdParty", value=0.5)
    )
    (package / "pyproject.toml").write_text(
        textwrap.dedent(
            """
            [build-system]
            requires = ["setuptools>=77"]
            build-backend = "setuptools.build_meta"

            [project]
            name = "thirdparty-fear"
            version = "2.0.1"
            dependencies = []

            [project.entry-points."fir_memory.backends"]
            thirdparty = "thirdparty_fear:ThirdParty"
            """
        )
    )
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--target", str(target), str(package)],
        check=True,
        capture_output=True,
    )  # fmt: skip
    result = subprocess.run(
        [sys.executable, "-m", "fir_memory.cli", "backends", "--check"],
        env={"PYTHONPATH": str(target), "PATH": ""},
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    row = next(line for line in result.stdout.splitlines() if line.startswith("thirdparty"))
    assert "thirdparty-fear" in row and "2.0.1" in row and row.rstrip().endswith("ok")
    assert any(line.startswith("knn") for line in result.stdout.splitlines())
