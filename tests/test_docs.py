"""Every ```python block of README.md and of docs/**/*.md runs, and the pages keep their facts.

One test per page (its id is the page's path): the page's python blocks run in
order in one namespace, in a temporary working directory, as written (their data
and step budgets are small). A block that raises fails the page; so does a
block that uses a path the library has deprecated. Blocks that are not meant to
run are marked ``sh``, ``text`` or ``toml``, never ``python``.
"""

from __future__ import annotations

import re
import sys
import time
import types
import warnings
from pathlib import Path

import pytest

import fir_memory

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
FENCE = re.compile(r"^```(\S*)[ \t]*$")
LANGUAGES = {"python", "sh", "text", "toml"}
"""The info strings a fence may have: python runs, the others are shown only."""
SECONDS_PER_PAGE = 60
"""A page's blocks use tiny data and step budgets: a few seconds on a quiet machine, far less than this."""


def page_id(page: Path) -> str:
    return page.relative_to(ROOT).as_posix()


def fences(page: Path) -> list[tuple[int, str, str]]:
    """(line of the opening fence, info string, code) of every fenced block of ``page``."""
    blocks = []
    lines = page.read_text(encoding="utf-8").splitlines()
    index = 0
    while index < len(lines):
        opening = FENCE.match(lines[index])
        if opening is None:
            index += 1
            continue
        end = index + 1
        while end < len(lines) and lines[end].rstrip() != "```":
            end += 1
        assert end < len(lines), f"{page_id(page)}:{index + 1}: a code block that is never closed"
        blocks.append((index + 1, opening.group(1), "\n".join(lines[index + 1 : end]) + "\n"))
        index = end + 1
    return blocks


def python_blocks(page: Path) -> list[tuple[int, str]]:
    return [(line, code) for line, language, code in fences(page) if language == "python"]


def in_process_backends() -> set[str]:
    return {info.name for info in fir_memory.list_backends() if info.distribution is None}


@pytest.mark.parametrize("page", PAGES, ids=page_id)
def test_the_python_blocks_run(page: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    registered = in_process_backends()
    module = types.ModuleType("docs_" + re.sub(r"\W", "_", page_id(page)))  # a module, as a script's would be
    monkeypatch.setitem(sys.modules, module.__name__, module)
    namespace = module.__dict__
    start = time.perf_counter()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            for line, code in python_blocks(page):
                # Padded so that a traceback names the page's own line numbers.
                exec(compile("\n" * line + code, str(page), "exec", dont_inherit=True), namespace)
    finally:
        for name in in_process_backends() - registered:  # a page may register a backend of its own
            fir_memory.registry.unregister_backend(name)
    seconds = time.perf_counter() - start
    moved = [  # the page's own code, not the library's, is what is judged here
        str(w.message)
        for w in caught
        if issubclass(w.category, DeprecationWarning) and w.filename == str(page)
    ]
    assert not moved, f"{page_id(page)} uses deprecated paths: {moved}"
    assert seconds < SECONDS_PER_PAGE, f"{page_id(page)} took {seconds:.0f} s"


@pytest.mark.parametrize("page", PAGES, ids=page_id)
def test_every_code_block_says_its_language(page: Path) -> None:
    for line, language, _ in fences(page):
        assert language in LANGUAGES, (
            f"{page_id(page)}:{line}: a block marked {language or 'nothing'!r}; "
            f"mark it one of {sorted(LANGUAGES)} (only python runs)"
        )


def test_the_docs_have_python_to_run() -> None:
    for name in (
        "README.md",
        "docs/forms.md",
        "docs/vector.md",
        "docs/memories.md",
        "docs/writing-a-backend.md",
    ):
        assert python_blocks(ROOT / name), f"{name} has no python block"


LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def anchors(page: Path) -> set[str]:
    """The heading anchors of a Markdown page, as GitHub makes them."""
    found = set()
    in_code = False
    for line in page.read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            in_code = not in_code
        if in_code or not line.startswith("#"):
            continue
        text = line.lstrip("#").strip().lower().replace("`", "")
        found.add(re.sub(r"[^\w\- ]", "", text).replace(" ", "-"))
    return found


@pytest.mark.parametrize("page", PAGES, ids=page_id)
def test_the_links_lead_somewhere(page: Path) -> None:
    for target in LINK.findall(page.read_text(encoding="utf-8")):
        if re.match(r"[a-z]+:", target):  # https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        linked = (page.parent / path).resolve() if path else page
        assert linked.exists(), f"{page_id(page)} links to {target}, which does not exist"
        if anchor and linked.suffix == ".md":
            assert anchor in anchors(linked), f"{page_id(page)} links to {target}: no such heading"


DEPRECATED = re.compile(
    r"fir_memory\.(reward|vec_reward|vec_signal|vec_shield|vec_experience|gym_vector|signal|shield|"
    r"experience|lagrangian|schedule|shaping|phobia|hazards|oracle|minigrid_codes)\b"
)


@pytest.mark.parametrize("page", PAGES, ids=page_id)
def test_the_pages_name_no_deprecated_path(page: Path) -> None:
    for number, line in enumerate(page.read_text(encoding="utf-8").splitlines(), 1):
        assert not DEPRECATED.search(line), (
            f"{page_id(page)}:{number} names a deprecated path: {line.strip()}"
        )


def test_the_backend_page_shows_the_kit_and_the_installed_check() -> None:
    page = ROOT / "docs" / "writing-a-backend.md"
    blocks = [code for _, code in python_blocks(page)]
    backend = next(code for code in blocks if "class CentroidMemory" in code)
    assert "from fir_memory.backend import" in backend  # the kit, not the core's inner modules
    test_file = next(code for code in blocks if "def test_centroid_keeps_the_contract" in code)
    assert 'check_backend("centroid")' in test_file  # as a package's tests call it once it is installed


RESULTS = ROOT / "docs" / "results.md"
REPORTS = ROOT / "evaluation" / "results"


def table(markdown: str, header_start: str) -> list[list[str]]:
    """The body rows of the first table whose header row starts with ``header_start``, as cells."""
    lines = markdown.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(header_start))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip().strip("|").split("|")])
    return rows


def condition(cell: str) -> str:
    """A table's condition: its first `code` span, else its first word."""
    code = re.search(r"`([^`]+)`", cell)
    return code.group(1) if code else cell.split()[0]


def figures(cells: list[str]) -> list[str]:
    """The numbers of a row's cells, intervals ([low, high]) and emphasis left out."""
    numbers = []
    for cell in cells:
        numbers += re.findall(r"\d[\d,.]*", re.sub(r"\[[^\]]*\]", "", cell.replace("**", "")))
    return numbers


def by_condition(rows: list[list[str]], first_figure: int) -> dict[str, list[str]]:
    return {condition(row[0]): figures(row[first_figure:]) for row in rows}


@pytest.mark.parametrize("page", [RESULTS, ROOT / "README.md"], ids=["results", "README"])
def test_the_results_page_and_the_readme_copy_the_study(page: Path) -> None:
    header = "| condition | seeds | LavaGapS5 | Dynamic-Obstacles-Random-5x5 |"
    study = (REPORTS / "study" / "README.md").read_text(encoding="utf-8")
    assert table(page.read_text(encoding="utf-8"), header) == table(study, header)
    assert "evaluation/results/study/README.md" in page.read_text(encoding="utf-8")


def test_the_results_page_copies_fear_that_pays() -> None:
    ours = table(RESULTS.read_text(encoding="utf-8"), "| condition | LavaGapS7 success / contacts |")
    report = (REPORTS / "fear-that-pays" / "README.md").read_text(encoding="utf-8")
    theirs = by_condition(table(report, "| condition | seeds | LavaGapS7 success |"), 2)
    for condition_name, numbers in by_condition(ours, 1).items():
        assert numbers == theirs[condition_name], condition_name


def test_the_results_page_copies_the_paper_preset() -> None:
    header = "| condition | LavaGapS5 | Dynamic-Obstacles-Random-5x5 | LavaCrossingS9N1 | DistShift1 |"
    ours = by_condition(table(RESULTS.read_text(encoding="utf-8"), header), 1)
    theirs = by_condition(table((REPORTS / "paper" / "README.md").read_text(encoding="utf-8"), header), 1)
    assert ours == theirs
