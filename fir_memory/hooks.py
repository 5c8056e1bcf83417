"""How the base class reaches the registry and the checkpoint format without importing them.

:class:`~fir_memory.memory.FearMemory` needs its backend's registry name (for fit
reports and checkpoints) and the checkpoint file format (for ``save`` and
``load``). The modules that own them, :mod:`fir_memory.registry` and
:mod:`fir_memory.checkpoint`, import the base class, so the base class cannot
import them back without an import circle. Instead each owner installs its
functions here when it is imported, and the base class calls them through here.
``import fir_memory`` (which any ``import fir_memory.<module>`` runs first) imports
both owners, so the functions are always installed by the time a memory exists.

This module imports nothing of fir-memory's but its errors.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

from fir_memory.errors import FirMemoryError

_name_of: Callable[[type], str | None] | None = None
_save: Callable[..., None] | None = None
_load: Callable[..., Any] | None = None


def install_registry(name_of: Callable[[type], str | None]) -> None:
    """Install the lookup of a backend class's registry name (called by :mod:`fir_memory.registry`)."""
    global _name_of
    _name_of = name_of


def install_checkpoint_format(save: Callable[..., None], load: Callable[..., Any]) -> None:
    """Install the checkpoint file format's writer and reader (called by :mod:`fir_memory.checkpoint`)."""
    global _save, _load
    _save, _load = save, load


def registry_name(cls: type) -> str | None:
    """The name under which ``cls`` is registered or installed, or None (also before the registry is)."""
    return None if _name_of is None else _name_of(cls)


def save(memory: Any, path: str | os.PathLike[str], **options: Any) -> None:
    """Write ``memory`` to ``path`` in the installed checkpoint format (``options``: its keywords)."""
    if _save is None:
        raise FirMemoryError("no checkpoint format is installed: import fir_memory first")
    _save(memory, path, **options)


def load(path: str | os.PathLike[str], **options: Any) -> Any:
    """Read the memory saved at ``path`` with the installed checkpoint format (``options``: its keywords)."""
    if _load is None:
        raise FirMemoryError("no checkpoint format is installed: import fir_memory first")
    return _load(path, **options)
