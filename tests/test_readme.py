"""The README keeps to its layer: what it is, the two commands, one quickstart, one headline table, links.

Its python blocks run in tests/test_docs.py, with those of every docs page.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
MAX_LINES = 250


def text() -> str:
    return README.read_text(encoding="utf-8")


def test_the_readme_is_short() -> None:
    count = len(text().splitlines())
    assert count <= MAX_LINES, f"README.md has {count} lines; the rest belongs under docs/"


def test_the_two_commands_are_shown_as_they_are() -> None:
    blocks = re.findall(r"```sh\n(.*?)```", text(), flags=re.S)
    commands = [line.split("#")[0].strip() for block in blocks for line in block.splitlines()]
    assert "make demo" in commands
    assert "make test" in commands


def test_the_own_project_install_uses_the_constraints_and_the_cpu_torch() -> None:
    pinned = re.search(r"^TORCH := torch==(\S+)$", (ROOT / "Makefile").read_text(), flags=re.M)
    assert pinned, "the Makefile pins torch"
    readme = text()
    cpu = f"pip install torch=={pinned.group(1)} --index-url https://download.pytorch.org/whl/cpu"
    assert cpu in readme
    assert "pip install -c constraints.txt -e . -e plugins/knn" in readme
    assert readme.index(cpu) < readme.index("pip install -c constraints.txt")
    assert f"torch=={pinned.group(1)}\n" in (ROOT / "constraints.txt").read_text()


def test_there_is_one_quickstart_block() -> None:
    blocks = re.findall(r"```python\n(.*?)```", text(), flags=re.S)
    assert any("model.learn(" in block and ".fit(" in block for block in blocks)


def test_the_readme_links_every_docs_page() -> None:
    readme = text()
    for page in sorted((ROOT / "docs").rglob("*.md")):
        link = page.relative_to(ROOT).as_posix()
        assert f"({link})" in readme, f"README.md does not link {link}"
