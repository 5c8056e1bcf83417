"""Edit a saved checkpoint as an editor would: for tests of what :func:`fir_memory.load` refuses.

The checkpoint digest is public (:func:`fir_memory.checkpoint.digest`), so anyone who
edits a file can recompute it. A backend's :meth:`~fir_memory.FearMemory.check_state`
is what stands between such an edit and a memory that lies; these two functions make
the edits its tests try::

    from fir_memory.testing.checkpoints import forge, read

    memory.save(path)
    counts = read(path)[1]["popcounts"].clone()
    counts[0] += 1
    forge(path, tensors={"popcounts": counts})  # digest recomputed
    with pytest.raises(CheckpointError):
        fir_memory.load(path)
"""

from __future__ import annotations

import json
import os
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from fir_memory import checkpoint

__all__ = ["forge", "read"]


def read(path: str | os.PathLike[str]) -> tuple[dict[str, str], dict[str, torch.Tensor]]:
    """A checkpoint's header metadata and its tensors, unchecked."""
    with safe_open(os.fspath(path), "pt") as archive:
        return dict(archive.metadata()), {name: archive.get_tensor(name) for name in archive.keys()}


def forge(
    path: str | os.PathLike[str],
    *,
    metadata: dict[str, str | None] | None = None,
    tensors: dict[str, torch.Tensor] | None = None,
    config: dict[str, Any] | None = None,
    encoder: dict[str, Any] | None = None,
    rehash: bool = True,
) -> tuple[dict[str, str], dict[str, torch.Tensor]]:
    """Edit a saved checkpoint in place and, with ``rehash``, recompute its public digest.

    Args:
        path: the checkpoint, rewritten.
        metadata: header fields to set; a value of None removes the field.
        tensors: tensors to set (added or replaced).
        config: config fields to set (merged into the saved config).
        encoder: encoder-state fields to set (merged into the saved encoder state).
        rehash: recompute ``sha256`` over the edited file, as a deliberate editor would.

    Returns:
        The metadata and tensors written.
    """
    saved_metadata, saved_tensors = read(path)
    edited = {**saved_metadata, **(metadata or {})}
    edited_tensors = {**saved_tensors, **(tensors or {})}
    if config:
        edited["config"] = json.dumps({**json.loads(edited["config"]), **config})
    if encoder:
        edited["encoder"] = json.dumps({**json.loads(edited["encoder"]), **encoder})
    if rehash:
        edited["sha256"] = checkpoint.digest(edited, edited_tensors)
    written = {name: value for name, value in edited.items() if value is not None}
    save_file(edited_tensors, os.fspath(path), metadata=written)
    return written, edited_tensors
