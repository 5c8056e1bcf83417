"""The development install holds the versions pinned in constraints.txt (the published results' versions)."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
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
