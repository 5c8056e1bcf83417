"""The development install: the versions pinned in constraints.txt (the published results' versions),
and editable installs that type checkers can follow."""

from __future__ import annotations

import importlib.util
import json
from importlib.metadata import PackageNotFoundError, distribution, version
from pathlib import Path

import pytest
from packaging.requirements import Requirement

CONSTRAINTS = Path(__file__).resolve().parents[1] / "constraints.txt"
RESULT_PACKAGES = (
    "torch",
    "numpy",
    "gymnasium",
    "minigrid",
    "stable-baselines3",
    "sb3-contrib",
    "safetensors",
)
"""The packages whose versions decide the published numbers."""


def _pins() -> dict[str, str]:
    pins = {}
    for line in CONSTRAINTS.read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            requirement = Requirement(line)
            pins[requirement.name.lower().replace("_", "-")] = str(requirement.specifier)
    return pins


def test_the_constraints_pin_every_package_the_results_depend_on():
    pins = _pins()
    for name in RESULT_PACKAGES:
        assert pins.get(name, "").startswith("=="), f"constraints.txt does not pin {name} exactly"


@pytest.mark.parametrize("name", RESULT_PACKAGES)
def test_the_installed_version_is_the_pinned_one(name):
    try:
        installed = version(name)
    except PackageNotFoundError:
        pytest.fail(f"{name} is not installed; `make install` installs it")
    specifier = Requirement(f"{name}{_pins()[name]}").specifier
    assert specifier.contains(installed, prereleases=True), (
        f"{name} {installed} is installed but constraints.txt pins {specifier}: run `make install` "
        "(or `make constraints` after an intended upgrade)"
    )


EDITABLE = {
    "fir-memory": "fir_memory",
    "fir-memory-knn": "fir_memory_knn",
    "fir-memory-hopfield": "fir_memory_hopfield",
    "fir-memory-ntm": "fir_memory_ntm",
    "fir-memory-nam": "fir_memory_nam",
    "fir-memory-eval": "fir_eval",
}
"""The distributions `make install` installs in editable mode, and their import packages."""


@pytest.mark.parametrize("name", sorted(EDITABLE))
def test_an_editable_install_is_a_path_entry_that_type_checkers_follow(name):
    try:
        dist = distribution(name)
    except PackageNotFoundError:
        pytest.skip(f"{name} is not installed")
    direct_url = dist.read_text("direct_url.json")
    if not direct_url or not json.loads(direct_url).get("dir_info", {}).get("editable"):
        pytest.skip(f"{name} is not an editable install")
    pth_files = [file for file in dist.files or () if file.name.endswith(".pth")]
    assert pth_files, f"the editable install of {name} has no .pth file"
    lines = [
        line.strip()
        for file in pth_files
        for line in Path(dist.locate_file(file)).read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    hooks = [line for line in lines if line.startswith(("import ", "import\t"))]
    assert not hooks, (
        f"{name} is installed through an import hook, which type checkers cannot follow: {hooks}; "
        "reinstall it (`make install`) with the package-dir setting of its pyproject.toml"
    )
    spec = importlib.util.find_spec(EDITABLE[name])
    assert spec is not None and spec.origin is not None
    entries = {Path(line).resolve() for line in lines}
    assert Path(spec.origin).resolve().parent.parent in entries  # the package is found on that path
