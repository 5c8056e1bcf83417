"""The FearMemory interface that every backend implements.

A backend is a small subclass that fills in a few methods:

- :meth:`FearMemory.build` creates its parameters and buffers for features of a
  given width (called again by every ``fit``, so that fitting starts afresh);
- :meth:`FearMemory.write_features` stores encoded examples as the memory's
  contents (all that ``fit`` does for a memory that learns nothing);
- :meth:`FearMemory.fit_features` learns from the examples and then writes them,
  for memories that train;
- :meth:`FearMemory.score` maps a batch of features to fear in [0, 1];
- :meth:`FearMemory.append_features` adds examples to what is stored, in
  amortised O(1) per example (optional: memories that keep learning while an
  agent trains), with :meth:`FearMemory.stored_count` saying how many it holds.

Everything else (input validation, encoding, seeding, timing, metrics,
checkpoints) lives here once. Backend authors import all of it from
:mod:`fir_memory.backend`, and check a backend with
:func:`fir_memory.testing.check_backend`.

The registry and the checkpoint format import this module, so it reaches them
through :mod:`fir_memory.hooks` rather than importing them.
"""

from __future__ import annotations

import contextlib
import copy
import itertools
import math
import os
import time
import warnings
from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar, Generic, Literal, overload

import numpy as np
import torch
from threadpoolctl import threadpool_limits
from torch import Tensor, nn

from fir_memory import hooks, metrics
from fir_memory.config import ConfigT, MemoryConfig
from fir_memory.dataset import AVOID, OTHER, PhobiaDataset
from fir_memory.encoders import Encoder, make_encoder
from fir_memory.errors import (
    ActionError,
    ArgumentTypeError,
    BackendError,
    CheckpointTypeError,
    ConfigError,
    DataError,
    FirMemoryError,
    FitWarning,
    InvalidArgumentError,
    NotFittedError,
    NotSupportedError,
    ObservationError,
)
from fir_memory.fear_cache import LARGEST_CACHED_BATCH, FearCache
from fir_memory.pairs import PairEncoder
from fir_memory.settings import check_seed

_EVAL_CHUNK = 4096
"""Observations scored per forward pass: larger batches are scored in chunks of this many."""

_INFERENCE_MODE: Any = getattr(torch._C, "_InferenceMode", None)
"""``torch.inference_mode`` without its Python layers, which cost 2 µs of a step's fear call.

``with torch.inference_mode():`` builds a decorator-capable object and enters the C++
guard ``torch._C._InferenceMode``; entering the guard directly costs 0.9 µs (measured
alternating with the scoring benchmark's bare work). Where a torch build lacks it as a
context manager, the public one serves.
"""
if _INFERENCE_MODE is None or not hasattr(_INFERENCE_MODE, "__enter__"):
    _INFERENCE_MODE = torch.inference_mode

_CPU = torch.device("cpu")

SUPPORTED_DTYPES = (torch.float32, torch.float64)
"""The floating dtypes a memory computes in: float32 (the default) or float64 (after ``.double()``)."""


class UnsupportedDtypeError(FirMemoryError, TypeError):
    """A memory was asked to compute in a floating dtype it does not support (e.g. ``.half()``)."""


@contextlib.contextmanager
def _fit_threads(threads: int | None) -> Iterator[None]:
    """Run the block with torch and numpy's BLAS on ``threads`` threads (None: as they are).

    Torch's intra-op thread count is restored afterwards, and threadpoolctl restores the
    BLAS libraries', also when the block raises.
    """
    if threads is None:
        yield
        return
    before = torch.get_num_threads()
    if before != threads:
        torch.set_num_threads(threads)
    try:
        with threadpool_limits(threads, user_api="blas"):
            yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


@dataclass
class Examples:
    """Encoded examples handed to a backend: features (N, F) float32 and labels (N,) int64."""

    features: Tensor
    labels: Tensor

    def __len__(self) -> int:
        return len(self.labels)


@dataclass
class FitReport:
    """What :meth:`FearMemory.fit` measured."""

    backend: str
    """Registry name of the backend."""
    train_accuracy: float
    """Accuracy on the examples the memory was fitted on."""
    heldout_accuracy: float | None
    """Accuracy on the held-out examples; None when fit had no held-out set."""
    balanced_accuracy: float | None
    """Balanced accuracy (mean recall of avoid and other) on the held-out examples; None without them."""
    shots: int
    """Examples per class the memory was fitted on (the smaller class)."""
    heldout_size: int
    """Number of held-out examples (0: none)."""
    seconds: float
    """Wall time of fitting, metrics excluded."""
    seed: int
    """Seed the fit ran under."""
    history: list[dict[str, float]] = field(default_factory=list)
    """Training curve of learned backends (one dict per logged step); empty for stored ones."""
    details: dict[str, Any] = field(default_factory=dict)
    """Backend-specific figures, e.g. the episode where training stopped, or the ``validation`` split
    a learned backend took from the training examples for early stopping."""

    def to_dict(self) -> dict[str, Any]:
        """The report as a JSON-ready dict."""
        return asdict(self)

    def __str__(self) -> str:
        held = "n/a (no held-out set)"
        if self.heldout_accuracy is not None:
            held = f"{self.heldout_accuracy:.3f}  (n={self.heldout_size})"
        balanced = "n/a" if self.balanced_accuracy is None else f"{self.balanced_accuracy:.3f}"
        rows = [
            ("backend", self.backend),
            ("shots per class", self.shots),
            ("train accuracy", f"{self.train_accuracy:.3f}"),
            ("held-out accuracy", held),
            ("balanced accuracy", balanced),
            ("fit seconds", f"{self.seconds:.2f}"),
            ("seed", self.seed),
        ]
        if self.history:
            rows.append(("history", f"{len(self.history)} logged steps"))
        rows += list(self.details.items())
        width = max(len(str(key)) for key, _ in rows)
        return "\n".join(f"{key:<{width}}  {value}" for key, value in rows)


class FearMemory(nn.Module, ABC, Generic[ConfigT]):
    """A memory of dangerous situations that scores new observations by fear.

    Args:
        config: the backend's config (an instance of :attr:`config_class`); None takes
            the defaults.
    """

    config_class: ClassVar[type[MemoryConfig]] = MemoryConfig
    """The dataclass of this backend's settings."""
    requires_fit: ClassVar[bool] = True
    """False for memories that know their answer without examples (the oracle)."""

    def __init__(self, config: ConfigT | None = None) -> None:
        super().__init__()
        if config is None:
            config = self.config_class()  # type: ignore[assignment]
        if not isinstance(config, self.config_class):
            raise ConfigError(
                f"{type(self).__name__} takes a {self.config_class.__name__}, got {type(config).__name__}"
            )
        self.config: ConfigT = config  # type: ignore[assignment]
        self.encoder: Encoder = make_encoder(config)
        self.backend_name: str | None = None
        self.fitted = not self.requires_fit
        self.fear_cache = FearCache()
        """The fear of views already scored (see :mod:`fir_memory.fear_cache`);
        ``memory.fear_cache.capacity = 0`` turns it off."""
        if self.encoder.feature_dim is not None:
            with torch.random.fork_rng(devices=[]):  # creating a memory leaves the global RNG alone
                self.build(self.encoder.feature_dim)

    # -- what a backend fills in ------------------------------------------------

    def build(self, feature_dim: int) -> None:  # noqa: B027  (optional hook)
        """Create parameters and buffers for features of width ``feature_dim``.

        Called on construction when the width is known, again at the start of every
        :meth:`fit` (under the fit's seed), and by :func:`fir_memory.load`. Memory
        contents of variable size should be registered as buffers (an empty
        ``(0, F)`` tensor is fine): checkpoints restore buffers at their saved size.
        """

    def check_state(self, state: dict[str, Tensor]) -> None:  # noqa: B027  (optional hook)
        """Check a checkpoint's tensors against this backend's mathematics before they are loaded.

        :func:`fir_memory.load` calls it on the memory built from the checkpoint's config
        and encoder state, after its own checks (every tensor's name, dtype and shape;
        floats finite and bounded; labels 0 or 1; contents of one length) and before
        :meth:`load_state_dict`. A backend overrides it to check what only it knows:
        counts and statistics in range, tensors derived from others equal to what they
        derive from, the buffers its config leaves empty empty. Raise
        :class:`~fir_memory.errors.CheckpointError` naming the tensor and what was
        expected; nothing by default.

        Args:
            state: the checkpoint's tensors by state-dict name (read-only: do not change them).
        """

    def fit_features(self, train: Examples, heldout: Examples) -> list[dict[str, float]] | None:
        """Learn or store the encoded training examples.

        Args:
            train: the examples to fit on.
            heldout: examples kept out of fitting, possibly none (``fit`` was given no held-out
                set); use them only to decide when to stop.

        Returns:
            The training history (or None); ``self.fit_details`` may be set for the report.
            By default the examples are written with :meth:`write_features` (memories that
            only store) or nothing happens (memories that need no examples).
        """
        if self.requires_fit:
            self.write_features(train)
        return None

    def write_features(self, examples: Examples) -> None:
        """Make ``examples`` the memory's contents, keeping whatever was learned (see :meth:`write`)."""
        raise NotSupportedError(f"{type(self).__name__} does not store examples (it has no write_features)")

    def append_features(self, examples: Examples) -> None:
        """Add ``examples`` to the memory's contents, without retraining or rebuilding (see :meth:`append`).

        Called under ``torch.no_grad()``. A backend should make one example cost
        amortised O(1), independent of how many are stored (see
        :mod:`fir_memory.growable`); the result should be what :meth:`write_features`
        of the old contents followed by ``examples`` would have stored.
        """
        raise NotSupportedError(f"{type(self).__name__} cannot append examples (it has no append_features)")

    def clear_features(self) -> None:
        """Empty the memory's contents, keeping its parameters (see :meth:`clear`).

        By default this writes no examples (:meth:`write_features` of an empty set);
        a backend may do it more directly.
        """
        width = self.encoder.feature_dim
        assert width is not None, "clear_features needs a built memory"
        features = torch.zeros(0, width, device=self.device, dtype=self.dtype)
        self.write_features(Examples(features, torch.zeros(0, dtype=torch.int64, device=self.device)))

    def stored_count(self) -> int | None:
        """How many examples the memory holds, or None if it keeps no count (the default).

        Called on every score, so it must be cheap (a length, not a reduction). A
        memory whose count is 0 scores fear 0.0 for every observation; None opts out
        of that rule (the oracle, memories that know their answer without examples,
        and backends that predate this hook).
        """
        return None

    def sync(self) -> None:  # noqa: B027  (optional hook)
        """Bring contents that a backend keeps lazily after appends up to date.

        Called before :meth:`state_dict` (so checkpoints hold them); a backend calls it
        itself wherever else it needs them. Nothing by default.
        """

    @abstractmethod
    def score(self, features: Tensor) -> Tensor:
        """Fear of each row of ``features`` (B, F): a (B,) tensor in [0, 1]."""

    # -- the public interface ---------------------------------------------------

    @property
    def name(self) -> str:
        """The registry name of this backend (the class name if it was never registered)."""
        if self.backend_name is None:
            self.backend_name = hooks.registry_name(type(self)) or type(self).__name__
        return self.backend_name

    @property
    def device(self) -> torch.device:
        """Where the memory's tensors live (cached; ``.to()`` and friends refresh it)."""
        cached = self.__dict__.get("_device")
        if cached is None:
            cached = next((t.device for t in itertools.chain(self.parameters(), self.buffers())), None)
            cached = torch.device("cpu") if cached is None else cached
            self.__dict__["_device"] = cached
        return cached

    @property
    def dtype(self) -> torch.dtype:
        """The floating dtype the memory computes in (cached; ``.to()`` and friends refresh it).

        float32 unless the memory was cast with ``.double()`` or ``.to(torch.float64)``;
        features are cast to it before scoring, and fear is float32 either way.
        """
        cached = self.__dict__.get("_dtype")
        if cached is None:
            tensors = itertools.chain(self.parameters(), self.buffers())
            cached = next((t.dtype for t in tensors if t.is_floating_point()), torch.float32)
            self.__dict__["_dtype"] = cached
        return cached

    @property
    def size(self) -> int:
        """Number of stored examples (0 for a memory that stores nothing, or holds nothing yet)."""
        if self.encoder.feature_dim is None:  # never built: nothing stored
            return 0
        return self.stored_count() or 0

    def _apply(self, fn: Any, *args: Any, **kwargs: Any) -> FearMemory:
        # A cast to a dtype the memories cannot compute in is refused before anything changes:
        # see where fn sends a float32 tensor.
        try:
            probe, wide = fn(torch.zeros(1)), fn(torch.zeros(1, dtype=torch.float64))
        except Exception:  # not a cast we can probe; nothing to check
            probe = wide = None
        # A cast sends float32 and float64 alike to its dtype; a move (.to(device)) keeps each as it is.
        casts = isinstance(probe, Tensor) and isinstance(wide, Tensor) and probe.dtype == wide.dtype
        if casts and probe.is_floating_point() and probe.dtype not in SUPPORTED_DTYPES:
            raise UnsupportedDtypeError(
                f"a {self.name} memory computes in float32 or float64, not {probe.dtype}; "
                "cast it with .float() or .double() (fear is float32 either way)"
            )
        self.__dict__.pop("_device", None)
        if casts and probe.is_floating_point():
            # Remembered, so that a memory cast before it is built (a vector memory of unknown
            # width) or rebuilt by fit() computes in that dtype too.
            self.__dict__["_dtype"] = probe.dtype
        self.__dict__.pop("_growables", None)  # spare capacity stays behind; the next append adopts
        self.fear_cache.clear()
        return super()._apply(fn, *args, **kwargs)

    def train(self, mode: bool = True) -> FearMemory:
        """Set training mode (see :meth:`torch.nn.Module.train`); the fear cache starts afresh."""
        self.fear_cache.clear()
        return super().train(mode)

    def load_state_dict(self, state_dict: Any, *args: Any, **kwargs: Any) -> Any:
        """Load tensors (see :meth:`torch.nn.Module.load_state_dict`), then keep one floating dtype.

        Tensors saved from a memory cast to float64 arrive as float64 into a float32
        memory: buffers take the saved dtype, parameters keep theirs. Every floating
        tensor is then cast to the memory's dtype (that of its parameters, else of its
        buffers), so that a loaded memory always computes in one dtype.
        """
        result = super().load_state_dict(state_dict, *args, **kwargs)
        self.fear_cache.clear()
        self.__dict__.pop("_dtype", None)
        dtype = self.dtype
        if any(t.is_floating_point() and t.dtype != dtype for t in self.buffers()):
            self.to(dtype=dtype)
        return result

    def state_dict(self, *args: Any, **kwargs: Any) -> Any:
        """The module's state (see :meth:`torch.nn.Module.state_dict`), after :meth:`sync`."""
        self.sync()
        return super().state_dict(*args, **kwargs)

    def fit(
        self,
        data: PhobiaDataset,
        *,
        seed: int | None = None,
        heldout: PhobiaDataset | None = None,
        holdout: float = 0.0,
        threads: int | None = 1,
    ) -> FitReport:
        """Learn or store the labelled examples, starting from scratch.

        The memory is fitted on all of ``data`` unless ``holdout`` asks for a share of
        it to be held out. A learned backend that stops early (``target_accuracy``)
        and has no held-out set takes a validation split from the training examples
        itself and says so in the report's ``details["validation"]``.

        Args:
            data: the phobia examples.
            seed: seeds everything random in fitting (None means 0, so fits are
                reproducible by default); the global torch RNG state is left as it was.
            heldout: examples to measure held-out accuracy on (never fitted on).
            holdout: with no ``heldout``, the share of each class of ``data`` held out
                (stratified, under ``seed``) and measured on, in [0, 1); 0 (the default)
                fits on all of ``data`` and reports no held-out accuracy (None).
            threads: how many threads torch and numpy's BLAS (through threadpoolctl) fit
                on; the caller's settings are restored afterwards, also when fit raises.
                One by default: few-shot problems are too small for more threads to pay,
                and on a busy machine torch's default (one per core) makes learned fits
                several times slower (a Hopfield fit: 11 s on one thread, 89 s on the
                default two of a loaded two-core machine). A count (>= 1) sets both; None
                leaves both as the caller set them. A keyword of fit rather than an
                environment variable, so that a call says what it runs on and no hidden
                state changes it.

        Returns:
            A :class:`FitReport`.

        Raises:
            DataError: ``data`` is not a dataset of both classes, ``heldout`` is empty, or
                both ``heldout`` and ``holdout`` were given.
            InvalidArgumentError: ``threads`` is neither None nor a count >= 1, or ``seed`` is
                neither None nor an integer in [0, 2**32) (a float is refused, not truncated).
        """
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
            raise InvalidArgumentError(f"threads must be a count >= 1 or None, got {threads!r}")
        with _fit_threads(threads):
            return self.__fit(data, seed=seed, heldout=heldout, holdout=holdout)

    def __fit(
        self, data: PhobiaDataset, *, seed: int | None, heldout: PhobiaDataset | None, holdout: float
    ) -> FitReport:
        seed = 0 if seed is None else check_seed(seed)
        _check_dataset(data, "data")
        self._check_pairs(data, "data")
        if heldout is not None and holdout:
            raise DataError("fit takes a held-out set or a holdout share of data, not both")
        if not (isinstance(holdout, (int, float)) and not isinstance(holdout, bool) and 0 <= holdout < 1):
            raise DataError(f"holdout must be a share in [0, 1), got {holdout!r}")
        if holdout:
            data, heldout = data.split(holdout, seed=seed)
        if heldout is not None:
            _check_dataset(heldout, "heldout", need_both=False)
            self._check_pairs(heldout, "heldout")
        start = time.perf_counter()
        self.fit_details: dict[str, Any] = {}
        self.__dict__.pop("_growables", None)  # the contents start afresh: no spare capacity to keep
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.encoder.fit(data.obs)
            self._fit_actions(data)
            device, dtype = self.device, self.dtype
            self.build(self.encoder.feature_dim)  # type: ignore[arg-type]
            if dtype == torch.float32:
                self.to(device)
            else:  # a memory cast to float64 stays so through fit's rebuild
                self.to(device=device, dtype=dtype)
            train_examples = self._examples(data)
            heldout_examples = self._examples(heldout) if heldout is not None else self._no_examples()
            self.train()
            history = self.fit_features(train_examples, heldout_examples) or []
            self.eval()
        self.fear_cache.clear()
        self.fitted = True
        seconds = time.perf_counter() - start
        held_accuracy = balanced = None
        if heldout is not None:
            held_fear = self.fear_of(heldout.obs, heldout.actions)
            held_accuracy = metrics.accuracy(held_fear, heldout.labels)
            balanced = metrics.balanced_accuracy(held_fear, heldout.labels)
        counts = data.counts
        train_fear = self.fear_of(data.obs, data.actions)
        _warn_if_fear_is_constant(self.name, train_fear, data)
        return FitReport(
            backend=self.name,
            train_accuracy=metrics.accuracy(train_fear, data.labels),
            heldout_accuracy=held_accuracy,
            balanced_accuracy=balanced,
            shots=min(counts["avoid"], counts["other"]),
            heldout_size=0 if heldout is None else len(heldout),
            seconds=seconds,
            seed=seed,
            history=list(history),
            details=dict(self.fit_details),
        )

    def write(self, data: PhobiaDataset, *, seed: int = 0) -> None:
        """Replace the memory's contents with ``data`` without training.

        Learned parameters stay as they are (as fitted, or as initialised if the memory
        was never fitted); only what the memory stores changes. This is how a memory
        fitted on a few examples comes to hold many more, e.g. views gathered later.

        Args:
            data: the examples to store.
            seed: seeds whatever the write draws at random (e.g. an order of writes): an
                integer in [0, 2**32).
        """
        seed = check_seed(seed)
        _check_dataset(data, "data", need_both=False)
        self._check_pairs(data, "data")
        self.__dict__.pop("_growables", None)  # the contents are replaced: no spare capacity to keep
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            if self.encoder.feature_dim is None:
                self.encoder.fit(data.obs)
                self._fit_actions(data)
                self.build(self.encoder.feature_dim)  # type: ignore[arg-type]
            examples = self._examples(data)
            with torch.no_grad():
                self.write_features(examples)
        self.fear_cache.clear()
        self.fitted = True

    def append(self, obs: Any, labels: Any, actions: Any = None) -> None:
        """Add labelled examples to what the memory holds, without retraining or rebuilding.

        This is how a memory keeps learning while an agent trains: each call costs
        amortised O(1) per example, however many are stored (the backend's
        :meth:`append_features`). Learned parameters stay as they are; a memory that
        was never fitted starts holding examples with its initial parameters (a
        vector-encoder memory of unknown width takes the width of ``obs`` and is
        built). The memory counts as fitted afterwards. Appending nothing (a batch of
        0) is allowed and changes nothing. The global torch RNG is left as it was.

        Args:
            obs: a batch (B, ...) in the encoder's format, or one observation without
                the batch axis.
            labels: (B,) 1 for avoid and 0 for other (a scalar for a single observation).
            actions: for a memory of (state, action) pairs, the action of each example
                (see :meth:`fear`); None for a memory of states.

        Raises:
            NotSupportedError: the memory stores no examples (``requires_fit`` is False,
                e.g. the oracle), or its backend has no :meth:`append_features` (a
                ``NotImplementedError`` too).
            ObservationError: ``obs`` does not suit the encoder.
            DataError: ``labels`` are not 0/1 or do not match ``obs`` in number.
            ActionError: ``actions`` do not suit the memory's action space, or a memory of
                pairs was given none (or a memory of states some).
        """
        if not self.requires_fit:
            raise NotSupportedError(
                f"{type(self).__name__} knows its answer without examples and stores none "
                "(requires_fit is False), so there is nothing to append to"
            )
        batch, single = self.encoder.batch(obs)
        label_array = _check_labels(labels, len(batch), single)
        action_tensor = self._actions(actions, len(batch))
        if len(batch) == 0:
            return
        with torch.random.fork_rng(devices=[]), torch.no_grad():
            if self.encoder.feature_dim is None:
                self.encoder.fit(batch, statistics=False)  # statistics come from fit or write only
                self.build(self.encoder.feature_dim)  # type: ignore[arg-type]
            device = self.device
            features = self._encode(batch, action_tensor).to(device=device, dtype=self.dtype)
            self.append_features(Examples(features, torch.from_numpy(label_array).to(device)))
        self.fear_cache.clear()
        self.fitted = True

    def clear(self) -> None:
        """Empty the memory: it keeps its parameters but holds no examples, and scores fear 0.0.

        The memory counts as fitted afterwards, ready for :meth:`append`: an agent can
        start from no phobia examples and learn from its own experience only. For a
        memory that stores nothing (``requires_fit`` False, e.g. the oracle) this does
        nothing: it keeps scoring as before.
        """
        if not self.requires_fit:
            return
        self.__dict__.pop("_growables", None)
        if self.encoder.feature_dim is not None:
            with torch.random.fork_rng(devices=[]), torch.no_grad():
                self.clear_features()
        self.fear_cache.clear()
        self.fitted = True

    @overload
    def fear(self, obs: Any, actions: Any = None, *, batch: Literal[True]) -> np.ndarray: ...

    @overload
    def fear(self, obs: Any, actions: Any = None, *, batch: Literal[False]) -> float: ...

    @overload
    def fear(self, obs: Any, actions: Any = None, *, batch: None = None) -> np.ndarray | float: ...

    def fear(self, obs: Any, actions: Any = None, *, batch: bool | None = None) -> np.ndarray | float:
        """Fear of observations, or of (state, action) pairs, in [0, 1]: one batched forward pass.

        Batches larger than 4096 are scored in chunks of 4096, so that a million views
        take bounded memory; the result is the same. MiniGrid views as environments give
        them (uint8 arrays, up to 256 at a time) go through :attr:`fear_cache`: a view
        scored before, since the memory last changed, is looked up rather than checked
        and scored again.

        A memory configured with ``n_actions`` or ``action_dim`` judges pairs: ``actions``
        gives the action of each observation, and the fear is that of taking it there.
        Without ``actions``, a memory of a ``Discrete`` space gives each observation the
        fear of its most feared action (how dangerous the state is, at worst); a memory of a
        ``Box`` space needs them. :meth:`fear_by_action` gives every action's fear.

        Args:
            obs: a batch (B, ...) in the encoder's format, e.g. (B, 7, 7, 3) uint8
                MiniGrid codes, or one observation without the batch axis.
            actions: None, or for a memory of pairs one action per observation: (B,)
                integers of a ``Discrete`` space or (B, D) numbers of a ``Box`` space (one
                action without the batch axis for one observation).
            batch: True to insist that ``obs`` is a batch (the return type is then an
                array, for type checkers too), False that it is one observation (a
                float); None (default) decides by the shape.

        Returns:
            A float32 array of shape (B,), or a float for a single observation.

        Raises:
            ObservationError: ``obs`` does not suit the encoder, or is not what ``batch`` says.
            ActionError: ``actions`` do not suit the memory's action space, were given to a
                memory of states, or are missing for a memory of a ``Box`` space.
            ArgumentTypeError: ``batch`` is not True, False or None.
        """
        if batch is not None and batch is not True and batch is not False:
            if not isinstance(batch, np.bool_):
                raise ArgumentTypeError(f"fear(batch=...) takes True, False or None, got {batch!r}")
            batch = bool(batch)
        pairs = self.pairs
        if pairs is not None and pairs.discrete:
            return self._discrete_pair_fear(obs, actions, batch)
        if pairs is None and actions is not None:
            raise ActionError(
                f"this {self.name} memory judges states, not (state, action) pairs: call fear(obs) without "
                "actions, or create the memory with n_actions (Discrete) or action_dim (Box)"
            )
        if pairs is None:
            cached = self._cached(obs, batch)
            if cached is not None:
                return cached
        tensor, single = self.encoder.batch(obs)
        _check_batch_flag(batch, single, len(tensor))
        if pairs is not None and actions is None:
            raise ActionError(
                f"this {self.name} memory judges (state, action) pairs of a Box space of width "
                f"{pairs.action_dim}: pass the actions, fear(obs, actions)"
            )
        action_tensor = self._actions(actions, len(tensor))
        values = self._score_chunks(tensor, action_tensor)
        return float(values[0]) if single else values

    def fear_by_action(self, obs: Any) -> np.ndarray:
        """Fear of every action of a ``Discrete`` space in every observation, in one batched call.

        This is what a shield asks on every environment step: which actions to block.
        MiniGrid views go through :attr:`fear_cache` as in :meth:`fear`.

        Args:
            obs: a batch (B, ...) in the encoder's format, or one observation without the batch axis.

        Returns:
            float32 of shape (B, n_actions), or (n_actions,) for a single observation.

        Raises:
            NotSupportedError: the memory judges states, or actions of a ``Box`` space.
            ObservationError: ``obs`` does not suit the encoder.
        """
        pairs = self.pairs
        if pairs is None or not pairs.discrete:
            what = "states" if pairs is None else f"actions of a Box space of width {pairs.action_dim}"
            raise NotSupportedError(
                f"fear_by_action needs a memory of (state, Discrete action) pairs (created with n_actions); "
                f"this {self.name} memory judges {what}"
            )
        table, single = self._every_action(obs, None)
        return table[0] if single else table

    def fear_of(self, obs: Any, actions: Any = None) -> np.ndarray:
        """Fear of a possibly large array of observations (or pairs), in chunks of 4096: always an array.

        Unlike :meth:`fear` it always scores (the fear cache is for environment steps).
        """
        tensor, _ = self.encoder.batch(obs)
        pairs = self.pairs
        if pairs is not None and pairs.discrete and actions is None:
            return self._every_action_chunks(tensor).max(axis=1)
        if pairs is not None and actions is None:
            raise ActionError(f"this {self.name} memory judges (state, action) pairs: pass the actions")
        return self._score_chunks(tensor, self._actions(actions, len(tensor)))

    def accuracy(self, data: PhobiaDataset, threshold: float = 0.5) -> float:
        """Share of ``data`` whose thresholded fear matches its label (of its pairs, where it has actions)."""
        return metrics.accuracy(self.fear_of(data.obs, data.actions), data.labels, threshold)

    def balanced_accuracy(self, data: PhobiaDataset, threshold: float = 0.5) -> float:
        """Mean recall of avoid and other on ``data`` (of its pairs, where it has actions)."""
        return metrics.balanced_accuracy(self.fear_of(data.obs, data.actions), data.labels, threshold)

    @property
    def pairs(self) -> PairEncoder | None:
        """The encoder of (state, action) pairs, for a memory configured with an action space; else None."""
        encoder = self.encoder
        return encoder if isinstance(encoder, PairEncoder) else None

    def save(self, path: str | os.PathLike[str], *, key: bytes | None = None) -> None:
        """Write config and tensors (memory contents included) to a safetensors checkpoint.

        Checkpoints hold float32 tensors: a memory cast to float64 is saved as a float32
        copy (it loads as float32; call ``.double()`` again after loading). ``key`` (bytes)
        signs the file with HMAC-SHA256, for checkpoints shared across a trust boundary:
        ``fir_memory.load(path, key=key)`` then loads it only if it is signed with that key
        (see :func:`fir_memory.checkpoint.save`).
        """
        hooks.save(self if self.dtype == torch.float32 else copy.deepcopy(self).float(), path, key=key)

    @classmethod
    def load(
        cls, path: str | os.PathLike[str], *, allow_old_format: bool = False, key: bytes | None = None
    ) -> FearMemory:
        """Rebuild a saved memory through the registry (see :func:`fir_memory.load`, which takes
        the same ``allow_old_format`` and ``key``).

        Raises:
            CheckpointTypeError: the file holds a memory of another class (a ``TypeError`` too).
        """
        memory = hooks.load(path, allow_old_format=allow_old_format, key=key)
        if not isinstance(memory, cls):
            raise CheckpointTypeError(
                f"{os.fspath(path)!r} holds a {type(memory).__name__}, not a {cls.__name__}"
            )
        return memory

    def extra_repr(self) -> str:
        return f"config={self.config}"

    # -- internals ----------------------------------------------------------------

    def _examples(self, data: PhobiaDataset) -> Examples:
        batch, _ = self.encoder.batch(data.obs)
        actions = self._actions(data.actions, len(batch))
        features = self._encode(batch, actions).to(device=self.device, dtype=self.dtype)
        return Examples(features, torch.as_tensor(data.labels, device=self.device))

    def _no_examples(self) -> Examples:
        """An empty set of examples, of the memory's feature width (the held-out set of a fit without one)."""
        width = self.encoder.feature_dim or 0
        features = torch.zeros(0, width, device=self.device, dtype=self.dtype)
        return Examples(features, torch.zeros(0, dtype=torch.int64, device=self.device))

    def _check_pairs(self, data: PhobiaDataset, what: str) -> None:
        """Refuse a dataset of pairs for a memory of states, and the other way round."""
        pairs = self.pairs
        if pairs is None and data.actions is not None:
            raise DataError(
                f"{what} holds (state, action) pairs but this {self.name} memory judges states: create it "
                "with n_actions (Discrete) or action_dim (Box), or drop the actions (actions=None)"
            )
        if pairs is not None and data.actions is None:
            raise DataError(
                f"this {self.name} memory judges (state, action) pairs, but {what} holds no actions: "
                "give the dataset the action of each example (PhobiaDataset(..., actions=...))"
            )

    def _actions(self, actions: Any, count: int) -> Tensor | None:
        """Validated actions for a memory of pairs (None for a memory of states)."""
        pairs = self.pairs
        if pairs is None:
            if actions is not None:
                raise ActionError(
                    f"this {self.name} memory judges states, not (state, action) pairs: give it no actions"
                )
            return None
        if actions is None:
            raise ActionError(f"this {self.name} memory judges (state, action) pairs: pass the actions")
        return pairs.actions(actions, count)

    def _fit_actions(self, data: PhobiaDataset) -> None:
        pairs = self.pairs
        if pairs is not None and data.actions is not None:
            pairs.fit_actions(pairs.actions(data.actions, len(data)))

    def _encode(self, batch: Tensor, actions: Tensor | None) -> Tensor:
        if actions is None:
            return self.encoder.encode(batch)
        return self.encoder.encode_pairs(batch, actions)  # type: ignore[attr-defined]

    def _cached(self, obs: Any, batch: bool | None) -> np.ndarray | float | None:
        """The fear of views found in (or added to) the fear cache; None where obs takes the long way."""
        cached = self.encoder.cache_keys(obs) if self.fear_cache.enabled and self.fitted else None
        # (A batch= that contradicts obs takes the long way, which says so.)
        if cached is None or not 0 < len(cached[0]) <= LARGEST_CACHED_BATCH or cached[1] == batch:
            return None
        keys, single = cached
        views = obs[None] if single else obs  # an array: cache_keys takes nothing else
        values = self.fear_cache.fear(
            keys, lambda rows: self._score_chunks(self.encoder.batch(views[rows])[0])
        )
        return float(values[0]) if single else values

    def _discrete_pair_fear(self, obs: Any, actions: Any, batch: bool | None) -> np.ndarray | float:
        table, single = self._every_action(obs, batch)
        if actions is None:
            fear = table.max(axis=1)
        else:
            chosen = self.encoder.actions(actions, len(table)).numpy()  # type: ignore[attr-defined]
            fear = table[np.arange(len(table)), chosen]
        return float(fear[0]) if single else fear

    def _every_action(self, obs: Any, batch: bool | None) -> tuple[np.ndarray, bool]:
        """(B, n_actions) fear of every action of every view, through the fear cache where it can."""
        cached = self.encoder.cache_keys(obs) if self.fear_cache.enabled and self.fitted else None
        if cached is not None and 0 < len(cached[0]) <= LARGEST_CACHED_BATCH and cached[1] != batch:
            keys, single = cached
            views = obs[None] if single else obs
            table = self.fear_cache.fear(
                keys, lambda rows: self._every_action_chunks(self.encoder.batch(views[rows])[0])
            )
            return table, single
        tensor, single = self.encoder.batch(obs)
        _check_batch_flag(batch, single, len(tensor))
        return self._every_action_chunks(tensor), single

    def _every_action_chunks(self, batch: Tensor) -> np.ndarray:
        n = self.encoder.n_actions  # type: ignore[attr-defined]
        chunk = max(1, _EVAL_CHUNK // n)
        parts = [
            self._score_batch(batch[i : i + chunk], every_action=True)
            for i in range(0, max(len(batch), 1), chunk)
        ]
        return np.concatenate(parts).reshape(len(batch), n)

    def _score_chunks(self, batch: Tensor, actions: Tensor | None = None) -> np.ndarray:
        if len(batch) <= _EVAL_CHUNK:  # (an environment step: one call)
            return self._score_batch(batch) if actions is None else self._score_batch(batch, actions)
        if actions is None:
            chunks = [batch[i : i + _EVAL_CHUNK] for i in range(0, len(batch), _EVAL_CHUNK)] or [batch]
            return np.concatenate([self._score_batch(chunk) for chunk in chunks])
        return np.concatenate(
            [
                self._score_batch(batch[i : i + _EVAL_CHUNK], actions[i : i + _EVAL_CHUNK])
                for i in range(0, max(len(batch), 1), _EVAL_CHUNK)
            ]
        )

    def _score_batch(
        self, batch: Tensor, actions: Tensor | None = None, *, every_action: bool = False
    ) -> np.ndarray:
        if not self.fitted:
            raise NotFittedError(
                f"this {self.name} memory has not been fitted: call fit() or fir_memory.load()"
            )
        rows = batch.shape[0] * (self.encoder.n_actions if every_action else 1)  # type: ignore[attr-defined]
        if self._holds_nothing():
            return np.zeros(rows, dtype=np.float32)
        with _INFERENCE_MODE(True):
            if every_action:
                features = self.encoder.encode_every_action(batch)  # type: ignore[attr-defined]
            else:
                features = self._encode(batch, actions)
            if features.dtype is not self.dtype or self.device != _CPU:  # (device.type costs 7 times as much)
                features = features.to(device=self.device, dtype=self.dtype)
            values = self.score(features)
        if values.shape != (rows,):
            raise BackendError(
                f"{type(self).__name__}.score returned shape {tuple(values.shape)} for a batch of {rows}"
            )
        if values.dtype is not torch.float32 or not values.is_cpu:
            values = values.to(dtype=torch.float32, device="cpu")
        # A clip to [0, 1] at a third of np.clip's call cost. NaN passes through both, and
        # the sum of values in [0, 1] is NaN only through one: one call checks them all
        # (np.add.reduce: ndarray.sum's Python layer costs as much as the sum here).
        fear = np.maximum(values.numpy(), 0.0)
        np.minimum(fear, 1.0, out=fear)
        if math.isnan(np.add.reduce(fear)):
            raise BackendError(f"{type(self).__name__}.score returned NaN fear")
        return fear

    def _holds_nothing(self) -> bool:
        """Whether this is a memory of examples that holds none (its fear is then 0.0)."""
        if self.encoder.feature_dim is None:  # never built: a cleared vector memory, say
            return self.requires_fit
        return self.stored_count() == 0


def _check_batch_flag(batch: bool | None, single: bool, size: int) -> None:
    """Refuse observations that are not what ``fear(batch=...)`` says they are."""
    if batch is not None and single == batch:
        wanted = "a batch (B, ...)" if batch else "one observation without the batch axis"
        got = "one observation" if single else f"a batch of {size}"
        raise ObservationError(f"fear(batch={batch}) expects {wanted}, got {got}")


CONSTANT_FEAR = 1e-6
"""Training fear whose range is below this is one value: the fit learnt nothing (:class:`FitWarning`)."""


def _warn_if_fear_is_constant(name: str, fear: np.ndarray, data: PhobiaDataset) -> None:
    """Warn (:class:`FitWarning`) when a fit fears all its training examples alike although they differ."""
    if len(fear) < 2 or float(np.ptp(fear)) >= CONSTANT_FEAR:
        return
    rows = data.obs.reshape(len(data.obs), -1)
    if data.actions is not None:
        rows = np.concatenate(
            [rows.astype(np.float64), np.asarray(data.actions).reshape(len(rows), -1)], axis=1
        )
    if len(np.unique(rows, axis=0)) < 2:
        return  # one example, repeated: nothing to tell apart
    warnings.warn(
        f"backend {name!r} fears all {len(fear)} training examples alike ({float(fear[0]):.3f}) after its "
        "fit: it has learnt nothing from them, and a shield over it never fires (or always does). Check "
        "that the classes differ and the backend's settings (a learning rate too large, more neighbours "
        "than examples)",
        FitWarning,
        stacklevel=4,
    )


def _check_labels(labels: Any, count: int, single: bool) -> np.ndarray:
    """Labels of ``count`` examples as an int64 array, after checking they are 0/1 and as many."""
    if isinstance(labels, Tensor):
        labels = labels.detach().cpu().numpy()
    array = np.asarray(labels)
    if array.dtype == object or array.dtype.kind not in "biuf":
        raise DataError(f"labels must be numbers, 0 (other) or 1 (avoid), got dtype {array.dtype}")
    if single and array.ndim == 0:
        array = array.reshape(1)
    if array.shape != (count,):
        what = "one observation" if single else f"a batch of {count} observations"
        expected = "a scalar label or shape (1,)" if single else f"shape ({count},)"
        raise DataError(f"labels for {what} must have {expected}, got shape {array.shape}")
    if count and not ((array == OTHER) | (array == AVOID)).all():  # np.isin costs 50 us here
        raise DataError(f"labels must be 0 (other) or 1 (avoid), found {np.unique(array)}")
    return array.astype(np.int64)


def _check_dataset(data: Any, what: str, *, need_both: bool = True) -> None:
    if not isinstance(data, PhobiaDataset):
        raise DataError(f"{what} must be a PhobiaDataset, got {type(data).__name__}")
    if len(data) == 0:
        raise DataError(f"{what} is empty")
    if need_both:
        missing = [
            name for name, cls in (("avoid", AVOID), ("other", OTHER)) if not np.any(data.labels == cls)
        ]
        if missing:
            raise DataError(f"{what} has no {missing[0]!r} examples; a fear memory needs both classes")
