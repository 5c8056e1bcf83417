"""Old import paths that keep working for one release, with a warning that names the new one.

A module that moved leaves a small module at its old path whose ``__getattr__``
is :func:`moved_names`: taking a name from it imports the name from its new home
and warns with a :class:`DeprecationWarning` that says where that is::

    __getattr__ = moved_names(__name__, {"FearReward": "fir_memory.wrappers.env:FearReward"})
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable, Mapping
from typing import Any


def moved_names(old_module: str, names: Mapping[str, str]) -> Callable[[str], Any]:
    """A module ``__getattr__`` that serves moved names from their new homes, with a warning.

    Args:
        old_module: the old module's name (its ``__name__``).
        names: each old name and its new home, ``"package.module:attribute"``.

    Returns:
        The ``__getattr__`` function for the old module.
    """

    def __getattr__(name: str) -> Any:  # noqa: N807 (the name of a module's hook)
        if name not in names:
            raise AttributeError(f"module {old_module!r} has no attribute {name!r}")
        module, _, attribute = names[name].partition(":")
        warnings.warn(
            f"{old_module}.{name} has moved: import {attribute} from {module} "
            f"(the old path goes away in the next release)",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(importlib.import_module(module), attribute)

    return __getattr__
