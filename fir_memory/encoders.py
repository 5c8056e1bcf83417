"""Encoders: raw observations in, float feature matrices out.

Every backend encodes through one of these, so that the memories differ only in
their memory mathematics. An encoder validates what it is given (shape, dtype,
values) and turns a batch into a ``(B, F)`` float32 tensor in one vectorised
operation.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
import torch
from torch import Tensor

from fir_memory import minigrid_codes as codes
from fir_memory.config import MemoryConfig
from fir_memory.errors import CheckpointError, ObservationError

_NUMPY_BATCH = 1024
"""Batches up to this size are one-hot encoded in numpy, larger ones in torch."""

_UINT8 = np.dtype(np.uint8)
_VIEW = (codes.VIEW_SIZE, codes.VIEW_SIZE, codes.CHANNELS)
_OBJECT_ONE_HOT = np.eye(codes.NUM_OBJECTS, dtype=np.float32)
"""Row ``c`` is the one-hot block of object code ``c``."""
_OBJECT_CODES = bytes(range(codes.NUM_OBJECTS))
"""The valid object codes, as the bytes that ``bytes.translate`` deletes."""
_BYTES_CHECK = 256
"""uint8 batches up to this size have their object codes checked through bytes, larger ones in numpy."""


class Encoder(ABC):
    """Turns a batch of observations into features of a fixed width."""

    feature_dim: int | None
    """Width of the features; None until :meth:`fit` has seen data (vector encoder)."""

    binary: bool
    """True when every feature is 0 or 1 (a backend may then use bit-packed search)."""

    ones_per_view: int | None = None
    """The number of ones in every encoded observation, where that is fixed (a one-hot per
    cell); None where it is not known. A binary search may then skip counting them."""

    @abstractmethod
    def batch(self, obs: Any) -> tuple[Tensor, bool]:
        """Validate observations and give them a batch axis.

        Args:
            obs: one observation or a batch of them.

        Returns:
            The batch as a tensor (no copy where possible) and whether the input was a
            single observation without a batch axis.
        """

    @abstractmethod
    def encode(self, batch: Tensor) -> Tensor:
        """Features of a validated batch, shape (B, feature_dim), float32."""

    def fit(self, obs: Any, *, statistics: bool = True) -> None:  # noqa: B027  (optional hook)
        """Learn what the encoder needs from training observations (nothing by default).

        Args:
            obs: the training observations.
            statistics: False to learn only what fixes the feature width (an append to a
                memory of unknown width), not statistics of the data.
        """

    def cache_keys(self, obs: Any) -> tuple[list[bytes], bool] | None:
        """Keys for observations as an environment gives them, for the fear cache, unchecked.

        Observations that the encoder would encode alike get equal keys (see
        :mod:`fir_memory.fear_cache`). Nothing is validated here: the memory validates
        (with :meth:`batch`) and scores only the observations it does not find, so every
        cached observation passed the checks once.

        Args:
            obs: one observation or a batch of them.

        Returns:
            One key per observation and whether ``obs`` was a single one, or None (the
            default) when observations of this form are not cached: always scored.
        """
        return None

    def state(self) -> dict[str, Any]:
        """What a checkpoint must hold to rebuild this encoder (JSON-ready)."""
        return {"feature_dim": self.feature_dim}

    def load_state(self, state: dict[str, Any]) -> None:  # noqa: B027  (optional hook)
        """Restore what :meth:`state` returned."""


def _as_array(obs: Any) -> np.ndarray:
    if isinstance(obs, (list, tuple)):
        try:
            obs = np.asarray(obs)
        except ValueError as error:  # ragged nesting
            raise ObservationError(
                f"expected observations of one shape (a regular nested list or an array), "
                f"got a ragged list: {error}"
            ) from None
    if not isinstance(obs, np.ndarray):
        raise ObservationError(
            f"expected a numpy array or torch tensor of observations, got {type(obs).__name__}"
        )
    if obs.dtype == object or obs.dtype.kind in "USV":
        raise ObservationError(f"expected a numeric array of observations, got dtype {obs.dtype}")
    return obs


def _as_tensor(obs: Any) -> Tensor:
    if isinstance(obs, Tensor):
        return obs.detach()
    return torch.from_numpy(np.ascontiguousarray(_as_array(obs)))


class MiniGridEncoder(Encoder):
    """One-hot of MiniGrid's symbolic image, optionally weighted towards the cell in front.

    Each of the 7 x 7 cells contributes a one-hot block of its object code (11
    values; with ``channels="all"`` also its colour and state codes, 20 values).
    With ``focus_sigma`` set, the block of a cell at distance d (Euclidean, in
    cells) from the cell in front of the agent is multiplied by exp(-d / sigma).

    Args:
        focus_sigma: the focus width in cells, or None for an unweighted one-hot.
        channels: "object" or "all".
    """

    def __init__(self, focus_sigma: float | None = None, channels: str = "object") -> None:
        self.focus_sigma = focus_sigma
        self.channels = channels
        self.block = codes.NUM_OBJECTS
        if channels == "all":
            self.block += codes.NUM_COLORS + codes.NUM_STATES
        cells = codes.VIEW_SIZE * codes.VIEW_SIZE
        self.feature_dim = cells * self.block
        self.binary = focus_sigma is None
        per_cell = 3 if channels == "all" else 1
        self.ones_per_view = cells * per_cell if self.binary else None
        starts = torch.arange(cells) * self.block
        if channels == "all":
            starts = starts.view(cells, 1) + torch.tensor(
                [0, codes.NUM_OBJECTS, codes.NUM_OBJECTS + codes.NUM_COLORS]
            )
        self._offsets = starts.reshape(1, cells * per_cell)
        weights = self._focus_weights(focus_sigma).reshape(cells, 1).expand(cells, per_cell)
        self._slot_weights = weights.reshape(1, cells * per_cell).contiguous()
        self._offsets_numpy = self._offsets.numpy().astype(np.int64)
        self._slot_weights_numpy = self._slot_weights.numpy().ravel()
        size = codes.VIEW_SIZE
        self._cell_weights_numpy = self._focus_weights(focus_sigma).numpy().reshape(size, size, 1)

    @staticmethod
    def _focus_weights(focus_sigma: float | None) -> Tensor:
        size = codes.VIEW_SIZE
        if focus_sigma is None:
            return torch.ones(size, size)
        x = torch.arange(size, dtype=torch.float32).view(size, 1)
        y = torch.arange(size, dtype=torch.float32).view(1, size)
        fx, fy = codes.FRONT_CELL
        distance = torch.sqrt((x - fx) ** 2 + (y - fy) ** 2)
        return torch.exp(-distance / focus_sigma)

    def batch(self, obs: Any) -> tuple[Tensor, bool]:
        # Checked in numpy, whose calls cost a fraction of torch's on arrays this small:
        # this runs on every environment step. A uint8 batch of the right shape (what a
        # vector env gives) passes every check but the codes' at the cost of a few attribute
        # reads; anything else takes the full checks below.
        if type(obs) is np.ndarray and obs.dtype is _UINT8 and obs.shape[1:] == _VIEW:
            if obs.size:
                self._check_codes(obs)
            return torch.from_numpy(np.ascontiguousarray(obs)), False
        if isinstance(obs, dict):
            raise ObservationError(
                "got a dict observation; pass its 'image' entry (the fear wrappers do this for you)"
            )
        array = obs.detach().cpu().numpy() if isinstance(obs, Tensor) else _as_array(obs)
        shape = array.shape
        if array.ndim not in (3, 4) or shape[-3:] != (codes.VIEW_SIZE, codes.VIEW_SIZE, codes.CHANNELS):
            hint = ""
            if array.ndim in (3, 4) and shape[-3:] == (3, 7, 7):
                hint = " (it looks channel-first: put the fear wrapper inside VecTransposeImage)"
            elif array.ndim in (3, 4) and shape[-1] == 3 and shape[-2] > 7:
                hint = " (it looks like RGB pixels: use MiniGrid's symbolic 'image', not a render)"
            raise ObservationError(
                "expected MiniGrid symbolic images of shape (7, 7, 3) or (B, 7, 7, 3), "
                f"got shape {shape}{hint}"
            )
        if array.dtype.kind not in "ui":
            raise ObservationError(
                f"expected integer object/colour/state codes (uint8), got dtype {array.dtype}"
            )
        if array.dtype.itemsize > 4 and array.dtype.kind == "u":
            raise ObservationError(
                f"expected object/colour/state codes as uint8 (or another integer type up to 32 bits "
                f"or int64), got dtype {array.dtype}: cast them with obs.astype(np.uint8)"
            )
        single = array.ndim == 3
        if single:
            array = array[None]
        if array.size:
            self._check_codes(array)
        return torch.from_numpy(np.ascontiguousarray(array)), single

    def _check_codes(self, array: np.ndarray) -> None:
        if self.channels == "object" and array.dtype is _UINT8 and _valid_objects(array):
            return  # the common case
        limits = (codes.NUM_OBJECTS, codes.NUM_COLORS, codes.NUM_STATES)
        checked = 1 if self.channels == "object" else 3
        for channel in range(checked):
            values = array[..., channel]
            low = 0 if array.dtype == np.uint8 else int(values.min())
            high = int(values.max())
            if low < 0 or high >= limits[channel]:
                name = ("object", "colour", "state")[channel]
                raise ObservationError(
                    f"{name} codes must lie in [0, {limits[channel] - 1}], found values in [{low}, {high}]"
                )

    def cache_keys(self, obs: Any) -> tuple[list[bytes], bool] | None:
        # Views straight from an environment: a uint8 array (7, 7, 3) or (B, 7, 7, 3). The key
        # is the bytes of the channels the encoder reads: the object codes alone (one byte in
        # three), or all three codes of every cell.
        if type(obs) is not np.ndarray or obs.dtype is not _UINT8:
            return None
        if obs.shape[1:] == _VIEW:
            single = False
        elif obs.shape == _VIEW:
            single = True
        else:
            return None
        data = obs.tobytes()
        width = codes.VIEW_SIZE * codes.VIEW_SIZE
        if self.channels == "object":
            data = data[:: codes.CHANNELS]
        else:
            width *= codes.CHANNELS
        return [data[start : start + width] for start in range(0, len(data), width)], single

    def encode(self, batch: Tensor) -> Tensor:
        # A one scattered into zeros at index cell * block + code (+ the colour and state
        # offsets with channels="all"). This runs on every environment step: up to
        # _NUMPY_BATCH views, numpy does it with less per-call cost than torch.
        size = batch.shape[0]
        if size <= _NUMPY_BATCH and batch.is_cpu:
            return self._encode_numpy(batch.numpy())
        cells = codes.VIEW_SIZE * codes.VIEW_SIZE
        if self.channels == "all":
            index = batch.reshape(size, cells * codes.CHANNELS).long().add_(self._offsets)
        else:
            index = batch.reshape(size, cells, codes.CHANNELS)[:, :, 0].long().add_(self._offsets)
        features = torch.zeros(size, self.feature_dim)
        if self.binary:
            return features.scatter_(1, index, 1.0)
        return features.scatter_(1, index, self._slot_weights.expand(size, -1))

    def _encode_numpy(self, batch: np.ndarray) -> Tensor:
        size = batch.shape[0]
        if self.channels == "object":
            # Each cell's row of the identity matrix, picked by its object code: one call.
            features = _OBJECT_ONE_HOT.take(batch[..., 0], axis=0)
            if not self.binary:
                features *= self._cell_weights_numpy
            return torch.from_numpy(features.reshape(size, self.feature_dim))
        cells = codes.VIEW_SIZE * codes.VIEW_SIZE
        offsets, weights = self._flat_offsets(size)
        if self.channels == "all":
            index = batch.reshape(size, cells * codes.CHANNELS) + offsets
        else:
            index = batch.reshape(size, cells, codes.CHANNELS)[:, :, 0] + offsets
        features = np.zeros(size * self.feature_dim, dtype=np.float32)
        features[index.ravel()] = 1.0 if weights is None else weights
        return torch.from_numpy(features.reshape(size, self.feature_dim))

    def _flat_offsets(self, size: int) -> tuple[np.ndarray, np.ndarray | None]:
        """Per-slot offsets into a flat (size * F) array, and the slot weights, for the last batch size.

        Environment steps encode batches of one size over and over: kept for the last size seen.
        """
        cached = self.__dict__.get("_flat")
        if cached is None or cached[0] != size:
            rows = np.arange(0, size * self.feature_dim, self.feature_dim, dtype=np.int64).reshape(size, 1)
            weights = None if self.binary else np.tile(self._slot_weights_numpy, size)
            cached = (size, self._offsets_numpy + rows, weights)
            self.__dict__["_flat"] = cached
        return cached[1], cached[2]

    def cell_view(self, features: Tensor) -> Tensor:
        """Features reshaped to (B, 7, 7, block), indexed [x, y] like the image."""
        return features.view(features.shape[0], codes.VIEW_SIZE, codes.VIEW_SIZE, self.block)


def _valid_objects(array: np.ndarray) -> bool:
    """Whether every object code of a uint8 batch of views (B, 7, 7, 3) is below NUM_OBJECTS.

    A few views (a vector step's) are checked by deleting the valid codes from the
    object channel's bytes: nothing left means all are valid. This runs on every
    environment step, and costs a fraction of a numpy reduction, whose first call after
    the agent's own work (a policy pass, the environment's step) takes some 20 µs.
    """
    if array.shape[0] <= _BYTES_CHECK:
        return not array.tobytes()[:: codes.CHANNELS].translate(None, _OBJECT_CODES)
    return bool(array[..., 0].max() < codes.NUM_OBJECTS)


class VectorEncoder(Encoder):
    """Float vectors, standardised by default with statistics of the data the memory was fitted on.

    The width is learnt from the first training data; NaN and infinite values are
    refused. With ``standardize`` (the default) :meth:`fit` records each feature's
    mean and standard deviation over the training observations and :meth:`encode`
    gives ``(x - mean) / std``, so that features measured in different units (a
    cart's position in metres, a pole's angle in radians) weigh alike in the
    memory's distances; a feature constant in the training data is only centred.
    The statistics are part of :meth:`state` and so of every checkpoint. They come
    from :meth:`~fir_memory.FearMemory.fit` and from the first
    :meth:`~fir_memory.FearMemory.write`; a memory built by appends alone takes its
    vectors as they are. A checkpoint saved without statistics loads without them.

    Args:
        standardize: standardise features with the training data's statistics.
    """

    binary = False

    def __init__(self, standardize: bool = True) -> None:
        self.feature_dim = None
        self.standardize = standardize
        self.mean: Tensor | None = None
        self.std: Tensor | None = None

    def batch(self, obs: Any) -> tuple[Tensor, bool]:
        tensor = _as_tensor(obs)
        if tensor.dtype.is_complex or tensor.dtype == torch.bool:
            raise ObservationError(f"expected real-valued vectors, got dtype {tensor.dtype}")
        if tensor.ndim not in (1, 2):
            raise ObservationError(
                f"expected vectors of shape (D,) or (B, D), got shape {tuple(tensor.shape)}"
            )
        single = tensor.ndim == 1
        if single:
            tensor = tensor.unsqueeze(0)
        if self.feature_dim is not None and tensor.shape[1] != self.feature_dim:
            raise ObservationError(
                f"expected vectors of width {self.feature_dim}, got shape {tuple(tensor.shape)}"
            )
        tensor = tensor.to(torch.float32)
        finite = torch.isfinite(tensor)
        if not bool(finite.all()):
            row = int((~finite).any(dim=1).nonzero()[0, 0])
            raise ObservationError(f"observation {row} of the batch contains NaN or infinite values")
        return tensor, single

    def encode(self, batch: Tensor) -> Tensor:
        batch = batch.to(torch.float32)
        if self.mean is None or self.std is None:
            return batch
        mean, std = self.mean, self.std
        if mean.device != batch.device:
            mean, std = mean.to(batch.device), std.to(batch.device)
        return (batch - mean) / std

    def fit(self, obs: Any, *, statistics: bool = True) -> None:
        tensor, _ = self.batch(obs)
        if self.feature_dim is None:
            self.feature_dim = int(tensor.shape[1])
        if not statistics:
            return
        if self.standardize and len(tensor):
            values = tensor.double()
            mean = values.mean(dim=0)
            std = values.std(dim=0, correction=0) if len(values) > 1 else torch.zeros_like(mean)
            # A feature (nearly) constant in the data is centred, not blown up.
            flat = std <= 1e-6 * mean.abs().clamp_min(1.0)
            self.mean = mean.float()
            self.std = torch.where(flat, torch.ones_like(std), std).float()
        else:
            self.mean = self.std = None

    def state(self) -> dict[str, Any]:
        return {
            "feature_dim": self.feature_dim,
            "standardize": self.standardize,
            "mean": None if self.mean is None else self.mean.tolist(),
            "std": None if self.std is None else self.std.tolist(),
        }

    def load_state(self, state: dict[str, Any]) -> None:
        self.feature_dim = state.get("feature_dim")
        self.standardize = bool(state.get("standardize", self.standardize))
        mean, std = state.get("mean"), state.get("std")
        if mean is None or std is None:
            self.mean = self.std = None
            return
        self.mean = torch.tensor(mean, dtype=torch.float32)
        self.std = torch.tensor(std, dtype=torch.float32)
        if self.feature_dim is not None and self.mean.shape != (self.feature_dim,):
            raise CheckpointError(
                f"the saved standardisation has shape {tuple(self.mean.shape)} for features of width "
                f"{self.feature_dim}: the checkpoint is damaged"
            )


def make_encoder(config: MemoryConfig) -> Encoder:
    """The encoder a config asks for."""
    if config.encoder == "minigrid":
        return MiniGridEncoder(config.focus_sigma, config.channels)
    return VectorEncoder(standardize=config.standardize)
