"""Exceptions raised by fir-memory.

Every error the library raises on bad input derives from :class:`FirMemoryError`
and from the built-in exception a caller would expect (``ValueError`` for a bad
value, ``ImportError`` for a plugin that fails to import, ...), so both
``except FirMemoryError`` and the usual built-in ``except`` clauses work.
"""

from __future__ import annotations


class FirMemoryError(Exception):
    """Base class of every error raised by fir-memory."""


class ConfigError(FirMemoryError, ValueError):
    """A config field has a bad value, or a field that does not exist was given."""

    def __init__(self, message: str, *, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


class ObservationError(FirMemoryError, ValueError):
    """An observation has the wrong shape, dtype or values for the encoder."""


class DataError(FirMemoryError, ValueError):
    """A phobia dataset is malformed (shapes, labels, missing class)."""


class MissingDataError(DataError, FileNotFoundError):
    """No phobia dataset exists at the given path."""


class NotFittedError(FirMemoryError, RuntimeError):
    """A memory that needs fitting was asked for fear before ``fit`` or ``load``."""


class UnknownBackendError(FirMemoryError, LookupError):
    """No backend of that name is installed or registered."""


class DuplicateBackendError(FirMemoryError):
    """Two sources claim the same backend name."""


class BackendImportError(FirMemoryError, ImportError):
    """A backend's plugin is installed but failed to import."""


class CheckpointError(FirMemoryError, ValueError):
    """A checkpoint file is corrupt, of another format, or does not match its backend."""


class MissingCheckpointError(CheckpointError, FileNotFoundError):
    """No checkpoint file exists at the given path."""
