"""The core's import graph has no circles, and plugins import only the backend author's kit.

Every ``import`` and ``from ... import`` of every module under ``fir_memory/`` is
read from its source (:mod:`ast`), wherever it stands: at the top, inside a
function, under ``if TYPE_CHECKING:``. An edge goes to the module imported; for
``from package import name`` to the submodule ``package.name`` when there is one,
else to the package itself. The implicit import of a module's parent packages is
not an edge (Python runs a package's ``__init__`` first whatever imports a
submodule, and it does so without circling back).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import fir_memory

CORE = Path(fir_memory.__file__).parent
ROOT = CORE.parent
PLUGINS = sorted((ROOT / "plugins").glob("*/fir_memory_*"))


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules_of(package: Path) -> dict[str, Path]:
    return {module_name(path, package.parent): path for path in sorted(package.rglob("*.py"))}


def imports_of(path: Path, name: str, known: set[str]) -> set[str]:
    """The modules that ``path`` (module ``name``) imports, anywhere in its code."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source = ".".join([*base, node.module] if node.module else base)
            else:
                source = node.module or ""
            for alias in node.names:
                submodule = f"{source}.{alias.name}"
                found.add(submodule if submodule in known else source)
    return found


def graph(package: Path) -> dict[str, set[str]]:
    modules = modules_of(package)
    known = set(modules)
    return {name: imports_of(path, name, known) & known for name, path in modules.items()}


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the graph as a list of modules (first repeated at the end), or None."""
    state: dict[str, int] = {}  # 1: on the path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for target in sorted(edges.get(node, ())):
            if state.get(target) == 1:
                return [*path[path.index(target) :], target]
            if target not in state:
                cycle = visit(target)
                if cycle:
                    return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(edges):
        if node not in state:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


def test_the_cycle_finder_finds_a_planted_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_function_level_and_relative_imports_are_edges(tmp_path):
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "one.py").write_text("def f():\n    from pkg import two\n")
    (package / "two.py").write_text("from . import one\n")
    edges = graph(package)
    assert edges["pkg.one"] == {"pkg.two"} and edges["pkg.two"] == {"pkg.one"}
    assert find_cycle(edges) == ["pkg.one", "pkg.two", "pkg.one"]


def test_no_module_of_the_core_imports_a_module_that_imports_it():
    edges = graph(CORE)
    assert "fir_memory.memory" in edges and "fir_memory.checkpoint" in edges
    cycle = find_cycle(edges)
    assert cycle is None, "import circle: " + " -> ".join(cycle or [])


def test_the_base_class_reaches_neither_the_registry_nor_the_checkpoint_format():
    edges = graph(CORE)
    assert not {"fir_memory.registry", "fir_memory.checkpoint"} & edges["fir_memory.memory"]
    assert not {"fir_memory.wrappers.sb3", "fir_memory.wrappers.env"} & edges["fir_memory.forms.shaping"]


@pytest.mark.parametrize("package", PLUGINS, ids=[path.name for path in PLUGINS])
def test_plugins_import_only_the_backend_kit_and_the_package(package):
    allowed = {"fir_memory", "fir_memory.backend"}
    for path in sorted(package.rglob("*.py")):
        name = module_name(path, package.parent)
        for target in imports_of(path, name, set(modules_of(CORE))):
            if target.split(".")[0] == "fir_memory":
                assert target in allowed, f"{name} imports {target}; plugins use fir_memory.backend"
