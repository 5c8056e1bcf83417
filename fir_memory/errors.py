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


class ActionError(FirMemoryError, ValueError):
    """Actions given to a memory of (state, action) pairs do not suit its action space."""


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


class CheckpointTypeError(CheckpointError, TypeError):
    """A checkpoint holds a memory of another class than the one asked to load it (``KNNMemory.load``)."""


class InvalidArgumentError(FirMemoryError, ValueError):
    """An argument has a bad value: a backend name that is not a name, scores and labels of unequal length."""


class ArgumentTypeError(FirMemoryError, TypeError):
    """An argument has the wrong type: not a FearMemory, not a backend class, not an agent with a gamma."""


class NotResetError(FirMemoryError, RuntimeError):
    """A wrapper was stepped (or asked for action masks) before its first ``reset``."""


class MissingInfoError(FirMemoryError, KeyError):
    """A vector env's step info lacks an entry the fear wrappers need (e.g. ``terminal_observation``)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class NotSupportedError(FirMemoryError, NotImplementedError):
    """The memory cannot do what was asked: append to one that stores nothing, write to a backend
    without ``write_features``, a hook its backend does not fill in."""


class BackendError(FirMemoryError, RuntimeError):
    """A backend broke the FearMemory contract: ``score`` gave the wrong shape, or NaN fear.

    Not bad input but a bug in the backend; :func:`fir_memory.testing.check_backend`
    finds such bugs before users do.
    """


class FitWarning(UserWarning):
    """A fit that finished but learnt nothing: the memory fears every training example alike.

    A warning, not an error: some fits cannot do better (more kNN neighbours than
    examples), and identical examples are not warned about at all. Anywhere else the
    memory is useless, and a shield over it never fires (or always does);
    ``warnings.simplefilter("error", FitWarning)`` turns it into an exception.
    """
