"""The checkpoint format: one safetensors file, tensors plus a JSON header.

This module owns saving and loading: :meth:`FearMemory.save` and
:meth:`FearMemory.load` call :func:`save` and :func:`load` through
:mod:`fir_memory.hooks`, which this module fills in when it is imported.

The header's metadata holds the format name and version, the backend's registry
name, its config, the encoder's state, whether the memory was fitted, the library
version and a SHA-256 digest; the tensors are the module's ``state_dict``, memory
contents included. Loading never unpickles anything: a file that is not a
safetensors checkpoint of this format, a pickle or a ``torch.save`` archive among
them, is refused before any of it is read as code.

Nor does loading trust what the file says. In this order, and each refusal a
:class:`~fir_memory.errors.CheckpointError` that names what was wrong:

1. the header: a safetensors header of this format and a readable version, at
   most 100 MB, strict JSON (no ``NaN`` or ``Infinity``, no nesting deep enough
   to exhaust the parser), the config a JSON object;
2. the digest (format 2): SHA-256 over the backend, config, encoder state and
   fitted flag exactly as saved and over every tensor's name, dtype, shape and
   bytes. A config edited by hand (``metric`` from l2 to cosine keeps every tensor
   name and shape, and would give a silently different memory) or a damaged
   tensor does not match it and is refused: change a memory through the library
   and save it again, never by editing its file;
3. the config: validated by the backend's config class (types, finite floats,
   the size bounds of :attr:`~fir_memory.config.MemoryConfig.size_limits`);
4. the layout: every tensor's name, dtype and shape against what the saved config
   builds, computed on PyTorch's meta device (which allocates nothing). An axis
   built empty is a variable-size one (stored contents) and may take any length;
   every other axis must match. So a config that asks for more than the file
   holds (an ntm ``hidden`` of a million in a 3 KB file) is refused before
   anything is allocated;
5. the values: every float tensor finite and at most :data:`MAX_MAGNITUDE` in
   magnitude, the backend's label buffers 0 or 1 and its content buffers of one
   length (see :class:`~fir_memory.config.MemoryConfig`);
6. only then is the memory built and loaded, and it must score one probe
   observation without error.

Format 1 (before the digest) still loads, with a warning, through every check but
the digest's.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import struct
import tempfile
import warnings
from collections.abc import Mapping
from importlib.metadata import PackageNotFoundError, version
from typing import Any

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from fir_memory import hooks
from fir_memory.config import MemoryConfig
from fir_memory.errors import CheckpointError, ConfigError, FirMemoryError, MissingCheckpointError
from fir_memory.memory import FearMemory
from fir_memory.registry import backend_class, name_of

FORMAT = "fir-memory-checkpoint"
FORMAT_VERSION = 2
"""The version this library writes."""
READABLE_VERSIONS = (1, 2)
"""The versions it reads: 1 is format 2 without the digest."""
MAX_MAGNITUDE = 1e15
"""Largest magnitude of a stored float: beyond it squares and sums over many features overflow float32."""
DIGEST_FIELDS = ("backend", "config", "encoder", "fitted")
"""The header fields the digest covers, with every tensor."""
_MAX_HEADER = 100_000_000

Layout = dict[str, tuple[torch.dtype, tuple[int, ...]]]
"""Tensor name -> (dtype, shape)."""


def save(memory: FearMemory, path: str | os.PathLike[str]) -> None:
    """Write ``memory`` to ``path`` atomically (a partly written file never replaces a good one).

    Args:
        memory: the memory to save.
        path: destination file, conventionally ``*.safetensors``.

    Raises:
        CheckpointError: the memory's backend is not registered, or ``path`` cannot be
            written (a folder, a missing folder, no permission).
    """
    name = memory.backend_name or name_of(type(memory))
    if name is None:
        raise CheckpointError(
            f"{type(memory).__name__} is not registered, so a checkpoint could not be loaded "
            "again; install it through an entry point or call register_backend first"
        )
    where = os.fspath(path)
    if os.path.isdir(where):
        raise CheckpointError(
            f"cannot save a checkpoint to {where!r}: it is a folder; give a file path such as "
            f"{os.path.join(where, 'memory.safetensors')!r}"
        )
    directory = os.path.dirname(os.path.abspath(where))
    if not os.path.isdir(directory):
        raise CheckpointError(
            f"cannot save a checkpoint to {where!r}: the folder {directory!r} does not exist"
        )
    if not memory.fitted:
        raise CheckpointError(
            f"cannot save this {name} memory to {where!r}: it is not fitted, so the checkpoint could "
            "not be used; call fit(), write() or append() first"
        )
    metadata = {
        "format": FORMAT,
        "format_version": str(FORMAT_VERSION),
        "backend": name,
        "config": json.dumps(memory.config.to_dict(), allow_nan=False),
        "encoder": json.dumps(memory.encoder.state(), allow_nan=False),
        "fitted": json.dumps(memory.fitted),
        "fir_memory_version": _version("fir-memory"),
    }
    tensors = {key: value.detach().cpu().contiguous().clone() for key, value in memory.state_dict().items()}
    metadata["sha256"] = digest(metadata, tensors)
    temporary = None
    try:
        handle, temporary = tempfile.mkstemp(dir=directory, suffix=".tmp")
        os.close(handle)
        save_file(tensors, temporary, metadata=metadata)
        os.replace(temporary, where)
    except OSError as error:
        raise CheckpointError(f"cannot save a checkpoint to {where!r}: {error.strerror or error}") from error
    finally:
        if temporary is not None and os.path.exists(temporary):
            os.remove(temporary)


def digest(metadata: Mapping[str, str], tensors: Mapping[str, torch.Tensor]) -> str:
    """SHA-256 of the header fields that decide a memory and of every tensor, as hex.

    Covers :data:`DIGEST_FIELDS` exactly as written (their JSON text) and each tensor's
    name, dtype, shape and bytes, in name order.

    Args:
        metadata: the checkpoint's header metadata.
        tensors: its tensors by name.

    Returns:
        The digest that :func:`save` writes as ``sha256`` and :func:`load` checks.
    """
    sha = hashlib.sha256()
    for field in DIGEST_FIELDS:
        text = str(metadata.get(field, "")).encode()
        sha.update(f"{field}:{len(text)}:".encode())
        sha.update(text)
    for name in sorted(tensors):
        tensor = tensors[name]
        sha.update(f"{name}:{tensor.dtype}:{tuple(tensor.shape)}:".encode())
        sha.update(_raw_bytes(tensor))
    return sha.hexdigest()


def read_metadata(path: str | os.PathLike[str]) -> dict[str, str]:
    """The header metadata of a checkpoint, after checking that it is one.

    Raises:
        MissingCheckpointError: no file at ``path``.
        CheckpointError: the file is not a fir-memory checkpoint (or is damaged).
    """
    where = os.fspath(path)
    if os.path.isdir(where):
        raise CheckpointError(f"{where!r} is a folder, not a checkpoint file")
    if not os.path.isfile(where):
        raise MissingCheckpointError(f"no checkpoint file at {where!r}")
    try:
        with open(where, "rb") as handle:
            head = handle.read(8)
            size = os.fstat(handle.fileno()).st_size
            if len(head) < 8:
                raise CheckpointError(f"{where!r} is not a fir-memory checkpoint: it is only {size} bytes")
            (length,) = struct.unpack("<Q", head)
            if length <= 0 or length > min(_MAX_HEADER, size - 8):
                raise CheckpointError(f"{where!r} is not a fir-memory checkpoint: {_what_is(head)}")
            raw = handle.read(length)
    except OSError as error:
        raise CheckpointError(f"cannot read {where!r}: {error.strerror or error}") from error
    try:
        header = _strict_json(raw)
    except (UnicodeDecodeError, ValueError, RecursionError) as error:
        raise CheckpointError(f"{where!r} is not a fir-memory checkpoint: its header is not JSON") from error
    metadata = header.get("__metadata__") if isinstance(header, dict) else None
    if not isinstance(metadata, dict) or metadata.get("format") != FORMAT:
        raise CheckpointError(
            f"{where!r} is a safetensors file but not a fir-memory checkpoint (no {FORMAT!r} header)"
        )
    if not all(isinstance(value, str) for value in metadata.values()):
        raise CheckpointError(f"{where!r} has a damaged header: its metadata values must all be strings")
    if metadata.get("format_version") not in [str(v) for v in READABLE_VERSIONS]:
        raise CheckpointError(
            f"{where!r} is checkpoint format version {metadata.get('format_version')}; "
            f"this fir-memory reads versions {', '.join(str(v) for v in READABLE_VERSIONS)}"
        )
    return metadata


def load(path: str | os.PathLike[str]) -> FearMemory:
    """Rebuild a saved memory: the backend through the registry, then its tensors, all checked first.

    Args:
        path: a file written by :meth:`FearMemory.save`.

    Returns:
        The memory, in eval mode, giving the same fear as when it was saved.

    Raises:
        MissingCheckpointError: no file at ``path``.
        CheckpointError: the file is not a checkpoint of this format, is damaged or was
            edited, or its config or tensors are not what its backend builds (see the
            module's docstring for every check); the message names the field or tensor.
        UnknownBackendError, BackendImportError: its backend is not installed or fails
            to import.
    """
    where = os.fspath(path)
    metadata = read_metadata(where)
    backend, config, encoder_state, fitted = _header_fields(where, metadata)
    state = _read_tensors(where)
    if metadata["format_version"] == "1":
        warnings.warn(
            f"{where!r} is checkpoint format 1, which carries no digest: its config and tensors "
            "cannot be verified against editing; save it again to add one",
            stacklevel=2,
        )
    elif metadata.get("sha256") != digest(metadata, state):
        raise CheckpointError(
            f"{where!r} does not match its digest: its config or tensors were changed after it was "
            "saved (edited by hand, or damaged). Change a memory through fir-memory and save it again"
        )
    cls = backend_class(backend)
    try:
        settings = _with_encoder_standardize(cls.config_class.from_dict(config), encoder_state)
    except ConfigError as error:
        raise CheckpointError(
            f"{where!r} holds a config that backend {backend!r} refuses: {error}"
        ) from error
    expected = _expected_layout(where, cls, settings, encoder_state)
    if expected is not None:
        _check_layout(where, backend, expected, state)
    _check_values(where, settings, expected, state)
    with torch.random.fork_rng(devices=[]):  # loading leaves the global RNG alone
        memory = cls(settings)
        memory.backend_name = backend
        _load_encoder(where, memory, encoder_state)
        if memory.encoder.feature_dim is not None:
            memory.build(memory.encoder.feature_dim)
    if expected is None:  # the backend could not be built on the meta device: check against the real one
        _check_layout(where, backend, _layout(memory.state_dict()), state)
    _fit_buffers(memory, state)
    try:
        memory.load_state_dict(state, strict=True)
    except RuntimeError as error:
        raise CheckpointError(
            f"{where!r} does not match backend {backend!r} as installed: {error}"
        ) from error
    memory.fitted = fitted
    memory.eval()
    _probe(where, memory)
    return memory


def describe(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The backend, config and versions a checkpoint records, without building it.

    Raises:
        MissingCheckpointError: no file at ``path``.
        CheckpointError: the file is not a readable checkpoint.
    """
    where = os.fspath(path)
    metadata = read_metadata(where)
    backend, config, _, fitted = _header_fields(where, metadata)
    return {
        "backend": backend,
        "config": config,
        "fitted": fitted,
        "fir_memory_version": metadata.get("fir_memory_version"),
    }


# -- the checks ---------------------------------------------------------------------


def _strict_json(text: str | bytes) -> Any:
    """JSON without the NaN and Infinity that Python's parser accepts by default."""

    def refuse(constant: str) -> Any:
        raise ValueError(f"{constant} is not a JSON number")

    return json.loads(text, parse_constant=refuse)


def _header_fields(
    where: str, metadata: Mapping[str, str]
) -> tuple[str, dict[str, Any], dict[str, Any], bool]:
    """Backend name, config, encoder state and fitted flag, each checked for its type."""
    parsed = {}
    for field in ("config", "encoder", "fitted"):
        if field not in metadata:
            raise CheckpointError(f"{where!r} has a damaged header: it lacks {field!r}")
        try:
            parsed[field] = _strict_json(metadata[field])
        except (ValueError, RecursionError) as error:
            raise CheckpointError(
                f"{where!r} has a damaged header: its {field!r} is not JSON ({error})"
            ) from error
    backend = metadata.get("backend")
    if not isinstance(backend, str) or not backend:
        raise CheckpointError(f"{where!r} has a damaged header: it names no backend")
    config, encoder_state, fitted = parsed["config"], parsed["encoder"], parsed["fitted"]
    if not isinstance(config, dict):
        raise CheckpointError(
            f"{where!r} has a damaged header: its config must be a JSON object of field names and "
            f"values, got {type(config).__name__}"
        )
    if not isinstance(encoder_state, dict):
        raise CheckpointError(
            f"{where!r} has a damaged header: its encoder state must be a JSON object, "
            f"got {type(encoder_state).__name__}"
        )
    width = encoder_state.get("feature_dim")
    if width is not None and (isinstance(width, bool) or not isinstance(width, int) or width < 1):
        raise CheckpointError(
            f"{where!r} has a damaged header: the encoder's feature_dim must be a positive integer or "
            f"null, got {width!r}"
        )
    if not isinstance(fitted, bool):
        raise CheckpointError(
            f"{where!r} has a damaged header: 'fitted' must be true or false, got {fitted!r}"
        )
    return backend, config, encoder_state, fitted


def _read_tensors(where: str) -> dict[str, torch.Tensor]:
    try:
        with safe_open(where, framework="pt") as archive:
            return {key: archive.get_tensor(key) for key in archive.keys()}
    except Exception as error:  # safetensors raises its own error types
        raise CheckpointError(f"{where!r} is damaged: {error}") from error


def _with_encoder_standardize(settings: MemoryConfig, encoder_state: Mapping[str, Any]) -> MemoryConfig:
    """The config with ``standardize`` as the saved vector encoder had it.

    Before the config field existed, ``memory.encoder.standardize = False`` was the
    way to take vectors as they are, and it still works: the encoder's saved state
    decides, and the loaded config says what it decided.
    """
    saved = encoder_state.get("standardize")
    if settings.encoder == "vector" and isinstance(saved, bool) and saved != settings.standardize:
        return dataclasses.replace(settings, standardize=saved)
    return settings


def _expected_layout(
    where: str, cls: type[FearMemory], config: MemoryConfig, encoder_state: dict[str, Any]
) -> Layout | None:
    """What ``config`` builds, on the meta device: nothing is allocated. None if the backend cannot."""

    class OnMeta(cls):  # type: ignore[valid-type,misc]
        def build(self, feature_dim: int) -> None:
            with torch.device("meta"):
                super().build(feature_dim)

    try:
        with torch.random.fork_rng(devices=[]):
            probe = OnMeta(config)
            _load_encoder(where, probe, encoder_state)
            if probe.encoder.feature_dim is not None:
                probe.build(probe.encoder.feature_dim)
            return _layout(probe.state_dict())
    except FirMemoryError:
        raise
    except Exception:  # a backend whose build needs real tensors: checked after building instead
        return None


def _load_encoder(where: str, memory: FearMemory, state: dict[str, Any]) -> None:
    """Restore the encoder's state, refusing one that does not fit the config."""
    width = memory.encoder.feature_dim
    saved = state.get("feature_dim")
    if width is not None and saved is not None and saved != width:
        raise CheckpointError(
            f"{where!r} has a damaged header: its encoder has feature_dim {saved}, but this config's "
            f"encoder gives {width}"
        )
    try:
        memory.encoder.load_state(state)
    except FirMemoryError as error:
        raise CheckpointError(f"{where!r} has a damaged encoder state: {error}") from error
    except Exception as error:
        raise CheckpointError(
            f"{where!r} has a damaged encoder state: {type(error).__name__}: {error}"
        ) from error
    width = memory.encoder.feature_dim
    if width is not None and (isinstance(width, bool) or not isinstance(width, int) or width < 1):
        raise CheckpointError(f"{where!r} has a damaged encoder state: feature_dim {width!r}")


def _layout(state: Mapping[str, torch.Tensor]) -> Layout:
    return {name: (tensor.dtype, tuple(tensor.shape)) for name, tensor in state.items()}


def _shape_text(shape: tuple[int, ...]) -> str:
    """A built shape with its variable axes (built empty) written N: ``(N, 68)``."""
    inner = ", ".join("N" if size == 0 else str(size) for size in shape)
    return f"({inner},)" if len(shape) == 1 else f"({inner})"


def _check_layout(where: str, backend: str, expected: Layout, state: Mapping[str, torch.Tensor]) -> None:
    """Every tensor of the file is one the config builds, of its dtype and shape (N: any length)."""
    unexpected = sorted(set(state) - set(expected))
    if unexpected:
        raise CheckpointError(
            f"{where!r} does not match backend {backend!r} with its saved config: it holds tensor "
            f"{unexpected[0]!r}, which that config does not build "
            f"(it builds: {', '.join(sorted(expected)) or 'none'})"
        )
    for name, tensor in state.items():
        dtype, shape = expected[name]
        if tensor.dtype != dtype:
            raise CheckpointError(
                f"{where!r}: tensor {name!r} has dtype {_dtype_name(tensor.dtype)}; backend {backend!r} "
                f"with its saved config expects {_dtype_name(dtype)}"
            )
        actual = tuple(tensor.shape)
        if len(actual) != len(shape) or any(e != 0 and a != e for a, e in zip(actual, shape, strict=False)):
            raise CheckpointError(
                f"{where!r}: tensor {name!r} has shape {actual}; backend {backend!r} with its saved "
                f"config expects {_shape_text(shape)} (N: any length)"
            )


def _check_values(
    where: str, config: MemoryConfig, expected: Layout | None, state: Mapping[str, torch.Tensor]
) -> None:
    """Finite, bounded floats; labels 0 or 1; content buffers of one length."""
    for name, tensor in state.items():
        if not tensor.dtype.is_floating_point or tensor.numel() == 0:
            continue
        values = tensor.float() if tensor.dtype.itemsize < 4 else tensor
        finite = torch.isfinite(values)
        if not bool(finite.all()):
            raise CheckpointError(
                f"{where!r}: tensor {name!r} holds NaN or infinite values; expected finite numbers"
            )
        largest = float(values.abs().max())
        if largest > MAX_MAGNITUDE:
            raise CheckpointError(
                f"{where!r}: tensor {name!r} holds values up to {largest:.3g} in magnitude; expected at "
                f"most {MAX_MAGNITUDE:.0e} (larger ones overflow float32 in distances and products)"
            )
    for name in type(config).label_buffers:
        tensor = state.get(name)
        if tensor is None or tensor.numel() == 0:
            continue
        if not bool(((tensor == 0) | (tensor == 1)).all()):
            found = np.unique(tensor.detach().float().numpy())[:6]
            raise CheckpointError(
                f"{where!r}: tensor {name!r} holds labels; expected only 0 (other) and 1 (avoid), "
                f"found {found}"
            )
    if expected is None:
        return
    lengths: dict[str, int] = {}
    for name in type(config).content_buffers:
        if name not in state or name not in expected:
            continue
        variable = [axis for axis, size in enumerate(expected[name][1]) if size == 0]
        if len(variable) == 1:
            lengths[name] = int(state[name].shape[variable[0]])
    filled = {name: length for name, length in lengths.items() if length}
    if len(set(filled.values())) > 1:
        described = ", ".join(f"{name} {length}" for name, length in filled.items())
        raise CheckpointError(
            f"{where!r}: the stored contents disagree in length ({described}); expected one entry per "
            "stored example in each"
        )
    longest = max(lengths.values(), default=0)
    for name in type(config).label_buffers:
        if name in lengths and lengths[name] != longest:
            raise CheckpointError(
                f"{where!r}: tensor {name!r} holds {lengths[name]} labels for {longest} stored examples; "
                "expected one label per example"
            )


def _probe(where: str, memory: FearMemory) -> None:
    """Score one observation: a memory that loads must be able to answer."""
    if not memory.fitted:
        return
    width = memory.encoder.feature_dim
    if memory.config.encoder == "minigrid":
        probe: np.ndarray = np.zeros((7, 7, 3), dtype=np.uint8)
    elif width is not None:
        probe = np.zeros(width, dtype=np.float32)
    else:
        return
    try:
        fear = memory.fear(probe)
    except Exception as error:
        raise CheckpointError(
            f"{where!r} loads but cannot score an observation: {type(error).__name__}: {error}"
        ) from error
    if not (isinstance(fear, float) and math.isfinite(fear) and 0.0 <= fear <= 1.0):
        raise CheckpointError(f"{where!r} loads but scores a fear of {fear!r}; expected a number in [0, 1]")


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


def _raw_bytes(tensor: torch.Tensor) -> memoryview:
    flat = tensor.detach().cpu().contiguous().reshape(-1)
    if flat.dtype != torch.uint8:
        flat = flat.view(torch.uint8)
    return memoryview(flat.numpy())


def _dtype_name(dtype: torch.dtype) -> str:
    return str(dtype).removeprefix("torch.")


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


hooks.install_checkpoint_format(save, load)  # what FearMemory.save and FearMemory.load call
