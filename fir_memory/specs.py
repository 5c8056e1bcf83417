"""Backend specs: a backend name with config overrides, written ``name[field=value,...]``.

``knn`` is the kNN backend with its defaults; ``knn[focus_sigma=1.0,k=3]`` the same
with two fields set. Values are read as ``true``/``false``, an integer, a float,
or else a string (quotes optional). ``None`` is not decided here: the words
``none``, ``None`` and ``null`` stay text, and a config field that may be None
reads them as None unless the word is one of its own choices (Hopfield's
``projection=none`` is the string). The spec string is also the label of that
condition in every table.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

from fir_memory.errors import ConfigError

_INTEGER = re.compile(r"[+-]?[0-9]+", re.ASCII)
_FLOAT = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?", re.ASCII)
_MAX_DIGITS = 4000
"""Longest integer read as a number (Python converts at most 4,300 digits)."""
_SPEC = re.compile(r"^\s*([A-Za-z][A-Za-z0-9_\-]*)\s*(?:\[(.*)\])?\s*$")


@dataclass(frozen=True)
class BackendSpec:
    """A backend name plus config overrides."""

    name: str
    """Registry name of the backend."""
    config: dict[str, Any] = field(default_factory=dict)
    """Config fields to set."""

    @property
    def label(self) -> str:
        """The canonical spec string, fields in the order given."""
        if not self.config:
            return self.name
        inner = ",".join(f"{key}={_format(value)}" for key, value in self.config.items())
        return f"{self.name}[{inner}]"

    def __str__(self) -> str:
        return self.label


def parse_spec(text: str) -> BackendSpec:
    """Parse ``name`` or ``name[field=value,...]``.

    Raises:
        ConfigError: the text is not of that form.
    """
    if not isinstance(text, str):
        raise ConfigError(f"a backend spec is a string such as 'knn[k=3]', got {type(text).__name__}")
    match = _SPEC.match(text)
    if not match:
        raise ConfigError(f"cannot read backend spec {text!r}; expected name or name[field=value,...]")
    name, inner = match.group(1), match.group(2)
    config: dict[str, Any] = {}
    if inner and inner.strip():
        for item in inner.split(","):
            key, sep, raw = item.partition("=")
            key = key.strip()
            if not sep or not key.isidentifier():
                raise ConfigError(
                    f"cannot read {item.strip()!r} in backend spec {text!r}; expected field=value"
                )
            if key in config:
                raise ConfigError(f"field {key!r} is set twice in backend spec {text!r}", field=key)
            config[key] = parse_value(raw.strip())
    return BackendSpec(name, config)


def split_outside_brackets(text: str, separator: str) -> list[str] | None:
    """Split ``text`` at each ``separator`` outside square brackets, pieces stripped.

    Returns:
        The pieces (empty ones included), or None when the brackets do not balance.
    """
    pieces, depth, start = [], 0, 0
    for index, char in enumerate(text):
        if char == "[":
            depth += 1
        elif char == "]":
            depth -= 1
        elif char == separator and depth == 0:
            pieces.append(text[start:index].strip())
            start = index + 1
        if depth < 0:
            return None
    pieces.append(text[start:].strip())
    return pieces if depth == 0 else None


def split_specs(text: str) -> list[BackendSpec]:
    """Parse a comma-separated list of specs; commas inside brackets belong to the spec."""
    if not isinstance(text, str):
        raise ConfigError(f"a backend list is a string such as 'knn,hopfield', got {type(text).__name__}")
    pieces = split_outside_brackets(text, ",")
    if pieces is None:
        raise ConfigError(f"unbalanced brackets in backend list {text!r}")
    return [parse_spec(piece) for piece in pieces if piece]


def parse_value(raw: str) -> Any:
    """Read one config value from text.

    An integer is ASCII digits with an optional sign (``3``, ``-2``); a float is a plain decimal
    with an optional exponent (``0.5``, ``-.5``, ``1e-3``, ``2.``). Anything else, underscores
    (``1_0``), other scripts' digits, ``inf`` and ``nan`` included, stays text, which a numeric
    config field then refuses by name; so do a decimal beyond float's range (``1e999``) and an
    integer of more than 4,000 digits.
    """
    lowered = raw.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    number = raw.strip()
    if _INTEGER.fullmatch(number) and len(number) <= _MAX_DIGITS:
        return int(number)
    if _FLOAT.fullmatch(number) and math.isfinite(float(number)):
        return float(number)
    if len(raw) >= 2 and raw[0] == raw[-1] and raw[0] in "'\"":
        return raw[1:-1]
    return raw


def _format(value: Any) -> str:
    if value is None:
        return "None"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str) and _reads_otherwise(value):
        return f"'{value}'"  # text that would read back as a number, a truth value or other text
    return str(value)


def _reads_otherwise(text: str) -> bool:
    """Whether ``text`` written bare in a spec reads back as something other than this text."""
    return text != text.strip() or parse_value(text) != text or not isinstance(parse_value(text), str)
