"""The backend registry: entry points of group ``fir_memory.backends``, plus in-process registrations.

A backend is installed by declaring, in its distribution's ``pyproject.toml``::

    [project.entry-points."fir_memory.backends"]
    mine = "my_package.memory:MyMemory"

Names are listed from package metadata without importing anything; a backend's
module is imported only when that backend is asked for. A plugin that fails to
import is reported with its distribution and the cause, and all the others keep
working.
"""

from __future__ import annotations

import difflib
import re
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from typing import Any, TypeVar, overload

from fir_memory import hooks
from fir_memory.errors import (
    ArgumentTypeError,
    BackendImportError,
    ConfigError,
    DuplicateBackendError,
    InvalidArgumentError,
    UnknownBackendError,
)
from fir_memory.memory import FearMemory
from fir_memory.specs import parse_spec

GROUP = "fir_memory.backends"
"""The entry-point group backends register under."""

MemoryT = TypeVar("MemoryT", bound=type[FearMemory])

_NAME = re.compile(r"^[a-z][a-z0-9_\-]*$")
_ENTRY_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_\-]*")
NAME_RULE = (
    "a backend name is a letter, then letters, digits, '_' or '-' (what a spec such as 'knn[k=3]' can name)"
)
"""The rule every entry-point name must follow to be a backend."""
_in_process: dict[str, type[FearMemory]] = {}


@dataclass(frozen=True)
class BackendInfo:
    """One installed or registered backend, described without importing it."""

    name: str
    """The name :func:`create` takes."""
    value: str
    """Where the class lives, as ``module:attr``."""
    distribution: str | None
    """The distribution that declares it; None for in-process registrations."""
    version: str | None
    """That distribution's version."""


def _all_entry_points() -> list[tuple[BackendInfo, EntryPoint]]:
    found: dict[tuple[str, str, str | None], tuple[BackendInfo, EntryPoint]] = {}
    for point in entry_points(group=GROUP):
        dist = getattr(point, "dist", None)
        dist_name = dist.metadata["Name"] if dist is not None else None
        version = dist.version if dist is not None else None
        info = BackendInfo(point.name, point.value, dist_name, version)
        found.setdefault((info.name, info.value, info.distribution), (info, point))
    return list(found.values())


def _entry_points() -> list[tuple[BackendInfo, EntryPoint]]:
    """The entry points whose names are valid backend names."""
    return [(info, point) for info, point in _all_entry_points() if _ENTRY_NAME.fullmatch(info.name)]


def invalid_entry_points() -> list[BackendInfo]:
    """Entry points of the group whose names break :data:`NAME_RULE`: never listed, never created."""
    return sorted(
        (info for info, _ in _all_entry_points() if not _ENTRY_NAME.fullmatch(info.name)),
        key=lambda info: (info.name, info.distribution or ""),
    )


def list_backends() -> list[BackendInfo]:
    """Every backend that entry points declare or that was registered in this process.

    Imports no plugin. A name claimed by two distributions appears once for each
    (and :func:`create` refuses it); an in-process registration replaces an entry
    point of the same name only when it was registered with ``override=True``.

    Returns:
        Records sorted by name.
    """
    records = [info for info, _ in _entry_points() if info.name not in _in_process]
    for name, cls in _in_process.items():
        records.append(BackendInfo(name, f"{cls.__module__}:{cls.__qualname__}", None, None))
    return sorted(records, key=lambda info: (info.name, info.distribution or ""))


def backend_names() -> list[str]:
    """The distinct names of :func:`list_backends`."""
    return sorted({info.name for info in list_backends()})


@overload
def register_backend(
    name: str, cls: None = None, *, override: bool = False
) -> Callable[[MemoryT], MemoryT]: ...
@overload
def register_backend(name: str, cls: MemoryT, *, override: bool = False) -> MemoryT: ...
def register_backend(name: str, cls: Any = None, *, override: bool = False) -> Any:
    """Register a backend class in this process; also usable as ``@register_backend(name)``.

    Args:
        name: lower-case name (letters, digits, ``_`` and ``-``).
        cls: a :class:`FearMemory` subclass; omit it to get a decorator.
        override: allow replacing a backend of the same name (registered or installed).

    Returns:
        The class (or the decorator).
    """
    if cls is None:
        return lambda decorated: register_backend(name, decorated, override=override)
    if not isinstance(name, str) or not _NAME.match(name):
        raise InvalidArgumentError(f"backend names are lower-case letters, digits, '_' and '-', got {name!r}")
    if not (isinstance(cls, type) and issubclass(cls, FearMemory)):
        raise ArgumentTypeError(f"register_backend({name!r}, ...) needs a FearMemory subclass, got {cls!r}")
    if not override:
        if name in _in_process and _in_process[name] is not cls:
            raise DuplicateBackendError(
                f"backend {name!r} is already registered in this process as "
                f"{_in_process[name].__module__}.{_in_process[name].__qualname__}; "
                "pass override=True to replace it"
            )
        installed = [info for info, _ in _entry_points() if info.name == name]
        if installed:
            raise DuplicateBackendError(
                f"backend {name!r} is already installed by {installed[0].distribution}; "
                "pass override=True to replace it in this process"
            )
    _in_process[name] = cls
    return cls


def unregister_backend(name: str) -> None:
    """Remove an in-process registration (installed entry points are untouched)."""
    _in_process.pop(name, None)


def backend_class(name: str) -> type[FearMemory]:
    """Import and return the class of backend ``name``.

    Raises:
        UnknownBackendError: nothing of that name, with the closest match and the
            installed names.
        DuplicateBackendError: two distributions declare that name.
        BackendImportError: the plugin failed to import; names its distribution.
    """
    if not isinstance(name, str):
        raise UnknownBackendError(f"a backend name is a string, got {type(name).__name__} {name!r}")
    if name in _in_process:
        return _in_process[name]
    candidates = [(info, point) for info, point in _entry_points() if info.name == name]
    if not candidates:
        for info in invalid_entry_points():
            if info.name == name:
                raise UnknownBackendError(
                    f"the entry point {name!r} of distribution {info.distribution} ({info.value}) is not a "
                    f"backend: {NAME_RULE}; the plugin must rename it"
                )
        raise UnknownBackendError(_unknown_message(name))
    if len(candidates) > 1:
        claimants = " and ".join(f"{info.distribution} ({info.value})" for info, _ in candidates)
        raise DuplicateBackendError(f"backend {name!r} is declared by {claimants}; uninstall one of them")
    info, point = candidates[0]
    try:
        cls = _load(point)
    except _PluginImportError as failure:  # sys.exit(), a KeyboardInterrupt of its own: the plugin's failure
        error = failure.error
        raise BackendImportError(
            f"backend {name!r} from distribution {info.distribution} ({info.value}) failed to "
            f"import: {type(error).__name__}: {error}"
        ) from error
    if not (isinstance(cls, type) and issubclass(cls, FearMemory)):
        raise BackendImportError(
            f"backend {name!r} from distribution {info.distribution} points at {info.value}, "
            f"which is not a FearMemory subclass"
        )
    return cls


class _PluginImportError(Exception):
    """Whatever a plugin raised at import, real Ctrl-C aside."""

    def __init__(self, error: BaseException) -> None:
        super().__init__(str(error))
        self.error = error


def _load(point: EntryPoint) -> Any:
    """Import an entry point; a real Ctrl-C (a SIGINT that arrived meanwhile) is raised on as it came.

    Any other exception, ``KeyboardInterrupt`` included when no SIGINT arrived, is the plugin's.
    """
    interrupted = threading.Event()
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.getsignal(signal.SIGINT)

        def note(signum: int, frame: Any) -> None:
            interrupted.set()
            if callable(previous):
                previous(signum, frame)
            elif previous != signal.SIG_IGN:
                raise KeyboardInterrupt

        try:
            signal.signal(signal.SIGINT, note)
        except ValueError:  # not allowed here after all: no SIGINT is noted
            previous = None
    try:
        return point.load()
    except KeyboardInterrupt as error:
        if interrupted.is_set():
            raise
        raise _PluginImportError(error) from error
    except BaseException as error:
        raise _PluginImportError(error) from error
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def create(name: str, /, **config: Any) -> FearMemory:
    """A new, unfitted memory of backend ``name``.

    Args:
        name: a name from :func:`list_backends`, or a backend spec such as
            ``"knn[focus_sigma=1.0]"`` (its fields, then ``config``, which wins).
        **config: fields of the backend's config dataclass; the rest take defaults (a field
            may be called ``name`` too: the backend's name is positional only).

    Returns:
        The memory.

    Raises:
        ConfigError: a field is unknown or has a bad value; the error names it.
    """
    if isinstance(name, str) and "[" in name:
        spec = parse_spec(name)
        name, config = spec.name, {**spec.config, **config}
    cls = backend_class(name)
    try:
        settings = cls.config_class.from_dict(config)
    except ConfigError as error:
        raise ConfigError(f"backend {name!r}: {error}", field=error.field) from error
    memory = cls(settings)
    memory.backend_name = name
    return memory


def name_of(cls: type[FearMemory]) -> str | None:
    """The registry name under which ``cls`` is registered or installed, if any."""
    for name, registered in _in_process.items():
        if registered is cls:
            return name
    value = f"{cls.__module__}:{cls.__qualname__}"
    for info, _ in _entry_points():
        if info.value == value:
            return info.name
    return None


def _unknown_message(name: str) -> str:
    names = backend_names()
    message = f"unknown fear-memory backend {name!r}."
    close = difflib.get_close_matches(name.lower(), names, n=1, cutoff=0.5)
    if close:
        message += f" Did you mean {close[0]!r}?"
    if names:
        message += f" Installed backends: {', '.join(names)}."
    else:
        message += " No backends are installed."
    return message + " Backends are found through the entry-point group " + repr(GROUP) + "."


hooks.install_registry(name_of)  # FearMemory.name looks its registry name up through this
