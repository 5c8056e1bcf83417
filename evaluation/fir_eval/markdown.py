"""Markdown tables for the reports, and the escaping of the text that users choose (condition labels).

A label is a user's spec, so it may hold anything: a newline, ``#``, ``|``, HTML or a link. Every
label goes into a report through :func:`md_text` (plain text) or :func:`md_code` (a code span), which
keep each label on its line and in its table cell, and render it as the text it is. The characters of
every ordinary label (letters, digits, ``[]=.,:+-`` and ``_`` inside a word) pass unchanged, so a
report of ordinary labels is byte for byte what it was.
"""

from __future__ import annotations

import re
import unicodedata
from collections.abc import Sequence

_PUNCTUATION = re.compile(r"[\\`*#|<>&~()!$]")
_LONE_UNDERSCORE = re.compile(r"(?<![A-Za-z0-9])_|_(?![A-Za-z0-9])")


def _visible_controls(text: str) -> str:
    """Control and line-breaking characters written as their escapes (``\\n``, ``\\x1b``, ``\\u2028``)."""

    def shown(char: str) -> str:
        if unicodedata.category(char) in ("Cc", "Zl", "Zp", "Cf") and char != "\u200d":
            return char.encode("unicode_escape").decode("ascii")
        return char

    return "".join(shown(char) for char in text)


def md_text(text: str) -> str:
    """``text`` as literal Markdown text on one line: markup characters backslash-escaped, ``_`` where it
    could start emphasis, control characters as escapes."""
    escaped = _PUNCTUATION.sub(lambda found: "\\" + found.group(0), str(text))
    escaped = _LONE_UNDERSCORE.sub(r"\\_", escaped)
    return _visible_controls(escaped)


def md_code(text: str, *, table: bool = False) -> str:
    """``text`` as a Markdown code span on one line (fenced by more backticks than it holds).

    Args:
        text: the text.
        table: the span sits in a table cell, where ``|`` must be escaped even in code.
    """
    body = _visible_controls(str(text))
    if table:
        body = body.replace("|", "\\|")
    longest = max((len(run) for run in re.findall(r"`+", body)), default=0)
    fence = "`" * (longest + 1)
    if body.startswith("`") or body.endswith("`"):
        body = f" {body} "
    return f"{fence}{body}{fence}"


def markdown_table(headers: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    """A Markdown table: a header row, its rule, then one row per entry of ``body``."""
    lines = ["| " + " | ".join(headers) + " |", "| " + " | ".join("---" for _ in headers) + " |"]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)
