"""The core's import graph has no circles, plugins import only the backend author's kit, and the
kernel is apart from MiniGrid: only :mod:`fir_memory.minigrid` imports it, and what ``import
fir_memory`` loads reaches neither MiniGrid nor gymnasium.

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
from collections.abc import Iterator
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


def imports_of(path: Path, name: str, known: set[str], *, module_level: bool = False) -> set[str]:
    """The modules that ``path`` (module ``name``) imports, anywhere in its code.

    With ``module_level``, only the imports that run when the module is imported: those
    inside a function's body (run when it is called) are left out.
    """
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in _walk(ast.parse(path.read_text(), filename=str(path)), module_level):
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


def _walk(tree: ast.AST, module_level: bool) -> Iterator[ast.AST]:
    """Every node of ``tree``; with ``module_level``, none in a function's body or ``if TYPE_CHECKING:``."""
    pending = [tree]
    while pending:
        node = pending.pop()
        yield node
        if module_level and isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            continue
        if module_level and isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            pending.extend(node.orelse)
            continue
        pending.extend(ast.iter_child_nodes(node))


def graph(package: Path, *, module_level: bool = False, external: bool = False) -> dict[str, set[str]]:
    """Each module's imports of modules of ``package``; with ``external``, of others (top-level names)."""
    modules = modules_of(package)
    known = set(modules)
    edges = {name: imports_of(path, name, known, module_level=module_level) for name, path in modules.items()}
    if external:
        return {name: {target.split(".")[0] for target in found - known} for name, found in edges.items()}
    return {name: found & known for name, found in edges.items()}


def reach(
    edges: dict[str, set[str]], start: str, targets: set[str], external: dict[str, set[str]]
) -> list[str]:
    """A chain of imports from ``start`` to a module of ``targets`` (core or external), or []."""
    chains = {start: [start]}
    pending = [start]
    while pending:
        node = pending.pop(0)
        for target in sorted(external.get(node, set()) & targets):
            return [*chains[node], target]
        for target in sorted(edges.get(node, ())):
            if target in targets:
                return [*chains[node], target]
            if target not in chains:
                chains[target] = [*chains[node], target]
                pending.append(target)
    return []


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


MINIGRID = "fir_memory.minigrid"
"""The sub-package of everything that knows MiniGrid."""


def test_only_the_minigrid_subpackage_imports_minigrid():
    for name, found in graph(CORE, external=True).items():
        if name != MINIGRID and not name.startswith(MINIGRID + "."):
            assert "minigrid" not in found, f"{name} imports minigrid; MiniGrid code lives in {MINIGRID}"


@pytest.mark.parametrize("start", ["fir_memory", "fir_memory.backend", "fir_memory.dataset"])
def test_the_kernel_reaches_neither_minigrid_nor_gymnasium_when_imported(start):
    edges = graph(CORE, module_level=True)
    subpackage = {name for name in edges if name == MINIGRID or name.startswith(MINIGRID + ".")}
    assert subpackage, "the MiniGrid sub-package is missing"
    chain = reach(
        edges, start, {"minigrid", "gymnasium"} | subpackage, graph(CORE, external=True, module_level=True)
    )
    assert not chain, "imported at once: " + " -> ".join(chain)


def test_the_dataset_module_reaches_neither_even_through_function_level_imports():
    edges = graph(CORE)
    chain = reach(edges, "fir_memory.dataset", {"minigrid", "gymnasium"}, graph(CORE, external=True))
    assert not chain, " -> ".join(chain)


def test_module_level_imports_leave_function_bodies_out(tmp_path):
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "one.py").write_text(
        "import os\nif TYPE_CHECKING:\n    import abc\n\ndef f():\n    import json\n    from pkg import two\n"
    )
    (package / "two.py").write_text("")
    assert graph(package)["pkg.one"] == {"pkg.two"}
    assert graph(package, module_level=True)["pkg.one"] == set()
    assert graph(package, external=True)["pkg.one"] == {"os", "abc", "json"}
    assert graph(package, external=True, module_level=True)["pkg.one"] == {"os"}
    assert reach(graph(package), "pkg.one", {"pkg.two"}, {}) == ["pkg.one", "pkg.two"]
