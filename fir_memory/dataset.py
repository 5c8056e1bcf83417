"""Labelled examples for fear memories: the dataset type and its two labels.

A :class:`PhobiaDataset` holds observations with ``avoid`` (:data:`AVOID`, 1) and
``other`` (:data:`OTHER`, 0) labels: what a memory is shown before an agent trains.
The observations may be anything an encoder accepts, MiniGrid views or float
vectors. This module needs neither gymnasium nor MiniGrid; the MiniGrid phobia data
is collected by :mod:`fir_memory.minigrid.collection`.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import zipfile
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fir_memory.errors import DataError, MissingDataError

AVOID = 1
"""The label of a dangerous situation, one to fear."""
OTHER = 0
"""The label of an ordinary situation."""

MAX_LOAD_BYTES = 256 * 1024 * 1024
"""Default bound on the uncompressed size of a dataset that :meth:`PhobiaDataset.load` reads (256 MiB,
about 1.8 million MiniGrid views)."""


@dataclass
class PhobiaDataset:
    """Observations with avoid (1) / other (0) labels.

    Args:
        obs: observations, shape (N, ...): MiniGrid images (N, 7, 7, 3) uint8, or any
            array the chosen encoder accepts.
        labels: shape (N,), 1 for avoid and 0 for other.
        meta: how the data was made (JSON-ready).
    """

    obs: np.ndarray
    labels: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        try:
            self.obs = np.asarray(self.obs)
            labels = np.asarray(self.labels)
        except (ValueError, TypeError) as error:  # ragged lists, objects numpy cannot stack
            raise DataError(f"obs and labels must be rectangular arrays of numbers: {error}") from error
        for name, array in (("obs", self.obs), ("labels", labels)):
            if array.dtype.kind not in "biuf":
                raise DataError(f"{name} must be an array of numbers, got dtype {array.dtype}")
        if not isinstance(self.meta, dict):
            raise DataError(f"meta must be a dict (JSON object), got {type(self.meta).__name__}")
        if labels.ndim != 1 or self.obs.ndim < 2 or len(labels) != len(self.obs):
            raise DataError(
                f"expected obs of shape (N, ...) and labels of shape (N,), got obs "
                f"{self.obs.shape} and labels {labels.shape}"
            )
        if labels.size and not np.isin(labels, (OTHER, AVOID)).all():
            raise DataError(f"labels must be 0 (other) or 1 (avoid), found {np.unique(labels)}")
        self.labels = labels.astype(np.int64)

    def __len__(self) -> int:
        return len(self.labels)

    @property
    def counts(self) -> dict[str, int]:
        """Number of examples per class."""
        return {"avoid": int(np.sum(self.labels == AVOID)), "other": int(np.sum(self.labels == OTHER))}

    def subset(self, index: np.ndarray) -> PhobiaDataset:
        """The examples at ``index`` (an integer or boolean array)."""
        return PhobiaDataset(self.obs[index], self.labels[index], dict(self.meta))

    def split(self, heldout: float = 0.2, *, seed: int = 0) -> tuple[PhobiaDataset, PhobiaDataset]:
        """Stratified random split into a training and a held-out part.

        Args:
            heldout: share of each class that goes to the held-out part, in (0, 1).
            seed: seed of the shuffle.

        Returns:
            (train, heldout); each class keeps at least one example on each side.
        """
        if not _is_number(heldout) or not 0 < heldout < 1:
            raise DataError(f"heldout must be a share in (0, 1), got {heldout!r}")
        rng = np.random.default_rng(_seed(seed))
        train_index, held_index = [], []
        for cls in (OTHER, AVOID):
            members = rng.permutation(np.flatnonzero(self.labels == cls))
            if len(members) < 2:
                raise DataError(f"class {cls} has {len(members)} example(s); a split needs 2")
            cut = min(max(1, round(heldout * len(members))), len(members) - 1)
            held_index.append(members[:cut])
            train_index.append(members[cut:])
        return (
            self.subset(np.sort(np.concatenate(train_index))),
            self.subset(np.sort(np.concatenate(held_index))),
        )

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the dataset to a compressed ``.npz`` file (no pickled objects)."""
        with open(path, "wb") as handle:
            np.savez_compressed(
                handle, obs=self.obs, labels=self.labels, meta=np.array(json.dumps(self.meta))
            )

    @classmethod
    def load(cls, path: str | os.PathLike[str], *, max_bytes: int = MAX_LOAD_BYTES) -> PhobiaDataset:
        """Read a dataset written by :meth:`save`; never unpickles anything.

        The sizes the archive declares are checked before anything is decompressed, so a
        small file that would inflate to gigabytes is refused at once.

        Args:
            path: an ``.npz`` file written by :meth:`save`.
            max_bytes: largest uncompressed size to read (default :data:`MAX_LOAD_BYTES`).

        Returns:
            The dataset.

        Raises:
            MissingDataError: no file at ``path`` (also a ``FileNotFoundError``).
            DataError: the file is not a phobia dataset, is damaged, or is larger than ``max_bytes``.
        """
        where = os.fspath(path)
        if not os.path.exists(where):
            raise MissingDataError(f"no phobia dataset at {where!r}")
        if os.path.isdir(where):
            raise DataError(f"{where!r} is a folder, not a phobia dataset (.npz)")
        try:
            _check_archive(where, max_bytes)
            with np.load(where, allow_pickle=False) as archive:
                missing = {"obs", "labels", "meta"} - set(archive.files)
                if missing:
                    raise DataError(f"{where!r} lacks the arrays {sorted(missing)}")
                meta = json.loads(str(archive["meta"][()]))
                if not isinstance(meta, dict):
                    raise DataError(
                        f"{where!r} has a damaged meta: a JSON object expected, got {type(meta).__name__}"
                    )
                return cls(archive["obs"], archive["labels"], meta)
        except DataError:
            raise
        except Exception as error:
            raise DataError(f"{where!r} is not a readable phobia dataset: {error}") from error


def _is_integer(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _count(value: Any, what: str) -> None:
    """Refuse anything but a positive integer, naming the argument."""
    if not _is_integer(value) or value < 1:
        raise DataError(f"{what} must be a positive integer, got {value!r}")


def _seed(seed: Any) -> int:
    """A seed as a non-negative int (numpy refuses the rest with a TypeError or ValueError)."""
    if not _is_integer(seed) or seed < 0:
        raise DataError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def _check_archive(where: str, max_bytes: int) -> None:
    """Refuse an ``.npz`` whose declared sizes exceed ``max_bytes``, before decompressing anything.

    Both the zip's own size of each member and the shape its ``.npy`` header declares
    are checked: numpy allocates what the header declares before it reads the data.
    """
    if not zipfile.is_zipfile(where):
        raise DataError(f"{where!r} is not a phobia dataset: it is not an .npz (zip) archive")
    total = 0
    with zipfile.ZipFile(where) as archive:
        for info in archive.infolist():
            total += info.file_size
            if total > max_bytes:
                raise DataError(
                    f"{where!r} would inflate to more than {max_bytes:,} bytes (member {info.filename!r} "
                    f"alone is {info.file_size:,}); pass a larger max_bytes to load it"
                )
            if not info.filename.endswith(".npy"):
                continue
            with archive.open(info) as member:
                shape, dtype = _npy_header(member)
            if dtype.hasobject:
                raise DataError(
                    f"{where!r} is not a readable phobia dataset: member {info.filename!r} holds Python "
                    "objects, which are never unpickled"
                )
            declared = math.prod(shape) * dtype.itemsize
            if declared > info.file_size:
                raise DataError(
                    f"{where!r} is damaged: member {info.filename!r} declares a {shape} {dtype} array "
                    f"({declared:,} bytes) in {info.file_size:,} bytes"
                )


def _npy_header(member: Any) -> tuple[tuple[int, ...], np.dtype]:
    fmt = np.lib.format
    major, minor = fmt.read_magic(member)
    if (major, minor) == (1, 0):
        shape, _, dtype = fmt.read_array_header_1_0(member)
    elif (major, minor) == (2, 0):
        shape, _, dtype = fmt.read_array_header_2_0(member)
    else:
        shape, _, dtype = fmt._read_array_header(member, (major, minor))  # noqa: SLF001  (3.0: no public reader)
    return tuple(int(size) for size in shape), dtype
