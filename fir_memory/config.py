"""Config dataclasses: one per backend, validated on construction.

A backend's settings are one dataclass deriving from :class:`MemoryConfig`, with
a one-line docstring under each field. Constructing it checks every field
against its type hint (``int``, ``float``, ``bool``, ``str``, ``Literal[...]``
and ``X | None``, where the words "none" and "null" written in a backend spec
mean None unless the field's other options take them) then checks the
upper bounds a backend declares in :attr:`MemoryConfig.size_limits`, and then
calls :meth:`MemoryConfig.validate` for ranges; a bad value raises
:class:`~fir_memory.errors.ConfigError` naming the field. A float field takes
finite numbers only (``inf`` and ``nan`` are refused, and so is anything beyond
float32's range, which is where the tensors live).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, TypeVar

from fir_memory.errors import ConfigError

ConfigT = TypeVar("ConfigT", bound="MemoryConfig")

FLOAT32_MAX = 3.4028234663852886e38
"""The largest finite float32: a float field beyond it would overflow the tensors it sets."""

TRAINING_LIMITS: Mapping[str, int] = {
    "episodes": 100_000,
    "query_per_class": 1_000_000,
    "support_per_class": 1_000_000,
}
"""Upper bounds of the shared episodic loop's fields (:class:`fir_memory.training.EpisodicConfig`).

A backend whose config derives from it includes these in its :attr:`MemoryConfig.size_limits`.
"""


@dataclass
class MemoryConfig:
    """Settings every backend accepts: how observations are encoded."""

    encoder: Literal["minigrid", "vector"] = "minigrid"
    """Observation encoder: "minigrid" (symbolic (7, 7, 3) image codes) or "vector" (float vectors)."""
    focus_sigma: float | None = None
    """MiniGrid only: weight cells by exp(-d / focus_sigma), d their distance to the front cell; None: off."""
    channels: Literal["object", "all"] = "object"
    """MiniGrid only: one-hot of the object code alone (539 features) or of object, colour and state (980)."""

    size_limits: ClassVar[Mapping[str, int]] = {}
    """Upper bounds of the integer fields that size tensors or loops, ``{field: maximum}``.

    Checked on construction, before anything is built, so that a typo (or a hostile
    checkpoint) cannot ask for gigabytes: e.g. ``{"hidden": 4096, "episodes": 100_000}``.
    """
    label_buffers: ClassVar[tuple[str, ...]] = ()
    """State-dict names of the buffers that hold labels: a checkpoint is loaded only if
    every value in them is 0 (other) or 1 (avoid)."""
    content_buffers: ClassVar[tuple[str, ...]] = ()
    """State-dict names of the buffers that hold one entry per stored example along their
    variable-size axis: a checkpoint is loaded only if those that are not empty agree in
    length, and its label buffers among them are as long as the longest."""

    def __post_init__(self) -> None:
        check_field_types(self)
        check_size_limits(self)
        self.validate()

    def validate(self) -> None:
        """Check ranges and relations between fields; subclasses extend it and call super()."""
        if self.focus_sigma is not None:
            require(self, "focus_sigma", self.focus_sigma > 0, "a positive number or None")
            require(self, "encoder", self.encoder == "minigrid", '"minigrid" when focus_sigma is set')

    def to_dict(self) -> dict[str, Any]:
        """The config as a JSON-ready dict."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls: type[ConfigT], values: dict[str, Any]) -> ConfigT:
        """Build a config, rejecting unknown field names with the list of known ones.

        Args:
            values: field names and values; missing fields take their defaults.

        Returns:
            The validated config.
        """
        if not isinstance(values, Mapping):
            raise ConfigError(
                f"{cls.__name__} takes a mapping of field names to values, got {type(values).__name__}"
            )
        known = [f.name for f in dataclasses.fields(cls)]
        unknown = [name for name in values if name not in known]
        if unknown:
            raise ConfigError(
                f"{cls.__name__} has no field {unknown[0]!r}; its fields are: {', '.join(known)}",
                field=unknown[0] if isinstance(unknown[0], str) else None,
            )
        return cls(**values)


def require(config: MemoryConfig, field: str, ok: bool, expected: str) -> None:
    """Raise a :class:`ConfigError` naming ``field`` unless ``ok``.

    Args:
        config: the config being validated.
        field: the offending field's name.
        ok: the condition that must hold.
        expected: what a good value looks like, e.g. "a positive integer".
    """
    if not ok:
        value = getattr(config, field)
        raise ConfigError(
            f"{type(config).__name__}.{field} must be {expected}, got {_show(value)}", field=field
        )


def check_field_types(config: MemoryConfig) -> None:
    """Check each field against its type hint, converting ints given for float fields."""
    hints = typing.get_type_hints(type(config))
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        hint = hints[field.name]
        ok, converted = _conform(value, hint)
        if not ok:
            raise ConfigError(
                f"{type(config).__name__}.{field.name} must be {_describe(hint)}, got {_show(value)}",
                field=field.name,
            )
        setattr(config, field.name, converted)


def check_size_limits(config: MemoryConfig) -> None:
    """Check the integer fields that :attr:`~MemoryConfig.size_limits` names against their bounds."""
    for name, maximum in type(config).size_limits.items():
        value = getattr(config, name, None)
        if isinstance(value, int) and not isinstance(value, bool) and value > maximum:
            raise ConfigError(
                f"{type(config).__name__}.{name} must be at most {maximum:,} (a bound on what one "
                f"memory may allocate or run), got {value!r}",
                field=name,
            )


def _conform(value: Any, hint: Any) -> tuple[bool, Any]:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        for option in typing.get_args(hint):
            ok, converted = _conform(value, option)
            if ok:
                return True, converted
        return False, value
    if origin is Literal:
        return value in typing.get_args(hint), value
    if hint is type(None):
        if isinstance(value, str) and value.lower() in _NONE_WORDS:
            return True, None
        return value is None, value
    if hint is bool:
        return isinstance(value, bool), value
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool), value
    if hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            try:
                number = float(value)
            except OverflowError:  # an int beyond any float
                return False, value
            return math.isfinite(number) and abs(number) <= FLOAT32_MAX, number
        return False, value
    if hint is str:
        return isinstance(value, str), value
    return True, value


def _show(value: Any, limit: int = 80) -> str:
    """``repr(value)``, shortened to ``limit`` characters."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _describe(hint: Any) -> str:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(option) for option in typing.get_args(hint))
    if origin is Literal:
        return "one of " + ", ".join(repr(choice) for choice in typing.get_args(hint))
    if hint is type(None):
        return "None"
    return _NAMES.get(hint, f"a {getattr(hint, '__name__', hint)}")


_NONE_WORDS = ("none", "null")
_NAMES = {int: "an integer", float: "a finite number", bool: "true or false", str: "a string"}
