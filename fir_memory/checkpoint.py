"""The checkpoint format: one safetensors file, tensors plus a JSON header.

The header's metadata holds the format name and version, the backend's registry
name, its config, the encoder's state and the library version; the tensors are
the module's ``state_dict``, memory contents included. Loading never unpickles
anything: a file that is not a safetensors checkpoint of this format, a pickle
or a ``torch.save`` archive among them, is refused before any of it is read as
code.
"""

from __future__ import annotations

import json
import os
import struct
import tempfile
from importlib.metadata import PackageNotFoundError, version
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from fir_memory.errors import CheckpointError, MissingCheckpointError
from fir_memory.memory import FearMemory

FORMAT = "fir-memory-checkpoint"
FORMAT_VERSION = 1
_MAX_HEADER = 100_000_000


def save(memory: FearMemory, path: str | os.PathLike[str]) -> None:
    """Write ``memory`` to ``path`` atomically (a partly written file never replaces a good one).

    Args:
        memory: the memory to save.
        path: destination file, conventionally ``*.safetensors``.
    """
    from fir_memory.registry import name_of

    name = memory.backend_name or name_of(type(memory))
    if name is None:
        raise CheckpointError(
            f"{type(memory).__name__} is not registered, so a checkpoint could not be loaded "
            "again; install it through an entry point or call register_backend first"
        )
    metadata = {
        "format": FORMAT,
        "format_version": str(FORMAT_VERSION),
        "backend": name,
        "config": json.dumps(memory.config.to_dict()),
        "encoder": json.dumps(memory.encoder.state()),
        "fitted": json.dumps(memory.fitted),
        "fir_memory_version": _version("fir-memory"),
    }
    tensors = {key: value.detach().cpu().contiguous().clone() for key, value in memory.state_dict().items()}
    directory = os.path.dirname(os.path.abspath(path))
    handle, temporary = tempfile.mkstemp(dir=directory, suffix=".tmp")
    os.close(handle)
    try:
        save_file(tensors, temporary, metadata=metadata)
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.remove(temporary)


def read_metadata(path: str | os.PathLike[str]) -> dict[str, str]:
    """The header metadata of a checkpoint, after checking that it is one.

    Raises:
        MissingCheckpointError: no file at ``path``.
        CheckpointError: the file is not a fir-memory checkpoint (or is damaged).
    """
    where = os.fspath(path)
    if not os.path.isfile(where):
        raise MissingCheckpointError(f"no checkpoint file at {where!r}")
    with open(where, "rb") as handle:
        head = handle.read(8)
        size = os.fstat(handle.fileno()).st_size
        if len(head) < 8:
            raise CheckpointError(f"{where!r} is not a fir-memory checkpoint: it is only {size} bytes")
        (length,) = struct.unpack("<Q", head)
        if length <= 0 or length > min(_MAX_HEADER, size - 8):
            raise CheckpointError(f"{where!r} is not a fir-memory checkpoint: {_what_is(head)}")
        raw = handle.read(length)
    try:
        header = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CheckpointError(f"{where!r} is not a fir-memory checkpoint: its header is not JSON") from error
    metadata = header.get("__metadata__") if isinstance(header, dict) else None
    if not isinstance(metadata, dict) or metadata.get("format") != FORMAT:
        raise CheckpointError(
            f"{where!r} is a safetensors file but not a fir-memory checkpoint (no {FORMAT!r} header)"
        )
    if metadata.get("format_version") != str(FORMAT_VERSION):
        raise CheckpointError(
            f"{where!r} is checkpoint format version {metadata.get('format_version')}; "
            f"this fir-memory reads version {FORMAT_VERSION}"
        )
    return metadata


def load(path: str | os.PathLike[str]) -> FearMemory:
    """Rebuild a saved memory: the backend through the registry, then its tensors.

    Args:
        path: a file written by :meth:`FearMemory.save`.

    Returns:
        The memory, in eval mode, giving the same fear as when it was saved.
    """
    from fir_memory.registry import create

    where = os.fspath(path)
    metadata = read_metadata(where)
    try:
        config = json.loads(metadata["config"])
        encoder_state = json.loads(metadata["encoder"])
        fitted = bool(json.loads(metadata["fitted"]))
        backend = metadata["backend"]
    except (KeyError, json.JSONDecodeError) as error:
        raise CheckpointError(f"{where!r} has a damaged header: {error}") from error
    with torch.random.fork_rng(devices=[]):  # loading leaves the global RNG alone
        memory = create(backend, **config)
        memory.encoder.load_state(encoder_state)
        if memory.encoder.feature_dim is not None:
            memory.build(memory.encoder.feature_dim)
    try:
        with safe_open(where, framework="pt") as archive:
            state = {key: archive.get_tensor(key) for key in archive.keys()}
    except Exception as error:
        raise CheckpointError(f"{where!r} is damaged: {error}") from error
    _fit_buffers(memory, state)
    try:
        memory.load_state_dict(state, strict=True)
    except RuntimeError as error:
        raise CheckpointError(
            f"{where!r} does not match backend {backend!r} as installed: {error}"
        ) from error
    memory.fitted = fitted
    memory.eval()
    return memory


def _fit_buffers(memory: FearMemory, state: dict[str, torch.Tensor]) -> None:
    """Resize buffers to the saved size: written memory contents vary in size."""
    for qualified, _ in list(memory.named_buffers()):
        if qualified not in state:
            continue
        owner_path, _, attribute = qualified.rpartition(".")
        owner = memory.get_submodule(owner_path) if owner_path else memory
        saved = state[qualified]
        current = getattr(owner, attribute)
        if current.shape != saved.shape or current.dtype != saved.dtype:
            owner.register_buffer(attribute, torch.empty_like(saved, device=current.device))


def _what_is(head: bytes) -> str:
    if head[:1] == b"\x80":
        return "it looks like a Python pickle, which is never loaded because unpickling can run code"
    if head[:2] == b"PK":
        return "it looks like a torch.save archive (pickle inside), which is never loaded"
    return "its header is not a safetensors header"


def _version(distribution: str) -> str:
    try:
        return version(distribution)
    except PackageNotFoundError:
        return "unknown"


def describe(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The backend, config and versions a checkpoint records, without building it."""
    metadata = read_metadata(path)
    return {
        "backend": metadata.get("backend"),
        "config": json.loads(metadata.get("config", "{}")),
        "fitted": json.loads(metadata.get("fitted", "false")),
        "fir_memory_version": metadata.get("fir_memory_version"),
    }
