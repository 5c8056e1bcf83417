"""One validation mechanism for every settings dataclass of fir-memory.

A settings class is a dataclass deriving from :class:`Settings`, with a one-line
docstring under each field. Constructing it checks, in this order:

1. every field against its type hint (:func:`check_field_types`): ``int``,
   ``float``, ``bool``, ``str``, ``Literal[...]``, ``X | None``, ``tuple[int, ...]``
   and ``tuple[int, int]`` (a list or 1-d array is taken as a tuple), and a class (an instance
   of it). Ints given for float fields become floats; a float field takes finite
   numbers within float32's range only; the words "none" and "null" (as written
   in a backend spec) mean None where the field allows None;
2. the upper bounds of :attr:`Settings.size_limits`;
3. :meth:`Settings.validate`, where a class checks ranges and relations with
   :func:`require`, once per rule (a rule that several classes share is one
   function they all call); a float that must be positive is checked with
   :func:`require_positive`, which takes float32's view of it (``1e-45`` is 0 there).

:func:`check_seed` is the one rule for seeds: integers in [0, 2**32).

Any bad value raises :class:`~fir_memory.errors.ConfigError` that names the field
(``error.field``). Frozen dataclasses work as well as mutable ones.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, ClassVar, Literal

import numpy as np

from fir_memory.errors import ConfigError, InvalidArgumentError

FLOAT32_MAX = 3.4028234663852886e38
"""The largest finite float32: a float field beyond it would overflow the tensors it sets."""
FLOAT32_TINY = 1.1754943508222875e-38
"""The smallest positive normal float32: a field that must be positive is at least this, since a
smaller number is 0 (or loses its precision) in the float32 tensors it sets."""
SEED_LIMIT = 2**32
"""Seeds are integers in [0, SEED_LIMIT): what torch, numpy and every seeded library accept alike."""


class Settings:
    """Base of the settings dataclasses: fields checked against their hints, then :meth:`validate`."""

    size_limits: ClassVar[Mapping[str, int]] = {}
    """Upper bounds of integer fields, ``{field: maximum}``, checked before :meth:`validate`.

    For the fields that size tensors or loops, so that a typo (or a hostile
    checkpoint) cannot ask for gigabytes: e.g. ``{"hidden": 4096, "episodes": 100_000}``.
    """

    ADDED_LATER: ClassVar[Mapping[str, Any]] = {}
    """Fields added after dicts of these settings were stored (results keys, checkpoint digests), with
    their defaults: at the default they are left out of :meth:`to_dict`, so what was stored keeps its
    key, while a value other than the default is written like any field."""

    def __post_init__(self) -> None:
        check_field_types(self)
        check_size_limits(self)
        self.validate()

    def validate(self) -> None:  # noqa: B027  (optional hook)
        """Check ranges and relations between fields with :func:`require`; extend it and call super()."""

    def to_dict(self) -> dict[str, Any]:
        """The settings as a JSON-ready dict (the :attr:`ADDED_LATER` fields only where not default)."""
        later = type(self).ADDED_LATER
        return {
            name: value
            for name, value in dataclasses.asdict(self).items()  # type: ignore[call-overload]
            if name not in later or value != later[name]
        }


def require(settings: Any, field: str, ok: bool, expected: str) -> None:
    """Raise a :class:`ConfigError` naming ``field`` unless ``ok``.

    Args:
        settings: the settings being validated.
        field: the offending field's name.
        ok: the condition that must hold.
        expected: what a good value looks like, e.g. "a positive integer".
    """
    if not ok:
        value = getattr(settings, field)
        raise ConfigError(
            f"{type(settings).__name__}.{field} must be {expected}, got {show(value)}", field=field
        )


def require_positive(
    settings: Any, field: str, *, maximum: float | None = None, or_none: bool = False
) -> None:
    """Require a float field positive in float32 (at least :data:`FLOAT32_TINY`) and at most ``maximum``.

    ``1e-45`` passes a plain ``> 0`` check but is 0 in float32; a divisor or a step size
    that small breaks the tensors it sets. A None value passes where ``or_none``.
    """
    value = getattr(settings, field)
    if or_none and value is None:
        return
    expected = "a positive number" if maximum is None else f"a positive number at most {maximum:g}"
    expected += f" (at least {FLOAT32_TINY:.4g}, float32's smallest normal)"
    if or_none:
        expected += " or None"
    ok = value >= FLOAT32_TINY and (maximum is None or value <= maximum)
    require(settings, field, ok, expected)


def check_seed(seed: Any, what: str = "seed") -> int:
    """A seed as an int, after checking it is an integer in [0, 2**32) (:data:`SEED_LIMIT`).

    Floats are refused rather than truncated, booleans rather than taken for 0 and 1.

    Raises:
        InvalidArgumentError: ``seed`` is not such an integer (the message names ``what``).
    """
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
        if 0 <= seed < SEED_LIMIT:
            return int(seed)
    raise InvalidArgumentError(f"{what} must be an integer in [0, 2**32), got {show(seed)}")


def check_field_types(settings: Any) -> None:
    """Check each field against its type hint, converting where it allows (int to float, list to tuple)."""
    hints = typing.get_type_hints(type(settings))
    for field in dataclasses.fields(settings):
        value = getattr(settings, field.name)
        hint = hints[field.name]
        ok, converted = conform(value, hint)
        if not ok:
            raise ConfigError(
                f"{type(settings).__name__}.{field.name} must be {describe(hint)}, got {show(value)}",
                field=field.name,
            )
        if converted is not value:
            object.__setattr__(settings, field.name, converted)  # frozen dataclasses too


def check_size_limits(settings: Any) -> None:
    """Check the integer fields that :attr:`~Settings.size_limits` names against their bounds."""
    for name, maximum in getattr(type(settings), "size_limits", {}).items():
        value = getattr(settings, name, None)
        if isinstance(value, int) and not isinstance(value, bool) and value > maximum:
            raise ConfigError(
                f"{type(settings).__name__}.{name} must be at most {maximum:,} (a bound on what one "
                f"memory may allocate or run), got {value!r}",
                field=name,
            )


def conform(value: Any, hint: Any) -> tuple[bool, Any]:
    """Whether ``value`` fits the type ``hint``, and the value converted to it."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        for option in typing.get_args(hint):
            ok, converted = conform(value, option)
            if ok:
                return True, converted
        return False, value
    if origin is Literal:
        choices = typing.get_args(hint)
        return any(value == choice and isinstance(value, type(choice)) for choice in choices), value
    if origin is tuple:
        return _conform_tuple(value, typing.get_args(hint))
    if hint is type(None):
        if isinstance(value, str) and value.lower() in _NONE_WORDS:
            return True, None
        return value is None, value
    if hint is bool:
        return isinstance(value, (bool, np.bool_)), bool(value) if isinstance(value, np.bool_) else value
    if hint is int:
        if isinstance(value, np.integer):
            return True, int(value)
        return isinstance(value, int) and not isinstance(value, bool), value
    if hint is float:
        return _conform_float(value)
    if hint is str:
        return isinstance(value, str), value
    if isinstance(hint, type):
        return isinstance(value, hint), value
    return True, value


def _conform_float(value: Any) -> tuple[bool, Any]:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return False, value
    try:
        number = float(value)
    except OverflowError:  # an int beyond any float
        return False, value
    if not (math.isfinite(number) and abs(number) <= FLOAT32_MAX):
        return False, value
    return True, value if type(value) is float else number


def _conform_tuple(value: Any, items: tuple[Any, ...]) -> tuple[bool, Any]:
    if isinstance(value, np.ndarray) and value.ndim == 1:
        value = value.tolist()
    if not isinstance(value, (tuple, list)):
        return False, value
    if len(items) == 2 and items[1] is Ellipsis:
        items = (items[0],) * len(value)
    if len(items) != len(value):
        return False, value
    converted = []
    for element, hint in zip(value, items, strict=True):
        ok, element = conform(element, hint)
        if not ok:
            return False, value
        converted.append(element)
    return True, tuple(converted)


def show(value: Any, limit: int = 80) -> str:
    """``repr(value)``, shortened to ``limit`` characters."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def describe(hint: Any) -> str:
    """A type hint in words: "an integer", "one of 'a', 'b'", "a FearSchedule or None"."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(describe(option) for option in typing.get_args(hint))
    if origin is Literal:
        return "one of " + ", ".join(repr(choice) for choice in typing.get_args(hint))
    if origin is tuple:
        items = typing.get_args(hint)
        if len(items) == 2 and items[1] is Ellipsis:
            return f"a sequence of {_plural(items[0])}"
        return f"a sequence of {len(items)} {_plural(items[0])}"
    if hint is type(None):
        return "None"
    if hint in _NAMES:
        return _NAMES[hint]
    return f"a {getattr(hint, '__name__', hint)}"


def _plural(hint: Any) -> str:
    return {int: "integers", float: "numbers", str: "strings", bool: "booleans"}.get(hint, "values")


_NONE_WORDS = ("none", "null")
_NAMES = {int: "an integer", float: "a finite number", bool: "true or false", str: "a string"}
