"""fir-memory: vicarious fear for reinforcement-learning agents.

A fear memory is shown a few labelled examples of dangerous situations; while an
agent trains, the memory's fear of each new observation becomes a dense negative
reward that keeps the agent away from hazards it has never touched.
"""

from fir_memory.checkpoint import load
from fir_memory.config import MemoryConfig
from fir_memory.dataset import PhobiaDataset
from fir_memory.errors import (
    ActionError,
    ArgumentTypeError,
    BackendError,
    BackendImportError,
    CheckpointError,
    CheckpointTypeError,
    ConfigError,
    DataError,
    DuplicateBackendError,
    FirMemoryError,
    FitWarning,
    InvalidArgumentError,
    MissingCheckpointError,
    MissingDataError,
    MissingInfoError,
    NotFittedError,
    NotResetError,
    NotSupportedError,
    ObservationError,
    UnknownBackendError,
)
from fir_memory.memory import Examples, FearMemory, FitReport
from fir_memory.registry import BackendInfo, create, list_backends, register_backend

__version__ = "0.1.0"

__all__ = [
    "ActionError",
    "ArgumentTypeError",
    "BackendError",
    "BackendImportError",
    "BackendInfo",
    "CheckpointError",
    "CheckpointTypeError",
    "ConfigError",
    "DataError",
    "DuplicateBackendError",
    "Examples",
    "FearMemory",
    "FirMemoryError",
    "FitWarning",
    "FitReport",
    "InvalidArgumentError",
    "MemoryConfig",
    "MissingCheckpointError",
    "MissingDataError",
    "NotFittedError",
    "MissingInfoError",
    "NotResetError",
    "NotSupportedError",
    "ObservationError",
    "PhobiaDataset",
    "UnknownBackendError",
    "create",
    "list_backends",
    "load",
    "register_backend",
]
