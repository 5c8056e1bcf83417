"""Markdown tables for the reports."""

from __future__ import annotations

from collections.abc import Sequence


def markdown_table(headers: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    """A Markdown table: a header row, its rule, then one row per entry of ``body``."""
    lines = ["| " + " | ".join(headers) + " |", "| " + " | ".join("---" for _ in headers) + " |"]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)
