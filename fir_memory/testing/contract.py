"""The backend contract, checked in one call: :func:`check_backend`.

In the spirit of gymnasium's ``check_env`` and scikit-learn's ``check_estimator``:
a backend's own test suite calls ``check_backend("mine")`` (or passes the class),
and a backend that breaks the contract gets a :class:`ContractError`, an
``AssertionError`` whose message and :attr:`~ContractError.point` name the point
it broke. The points, in the order they are checked, are :data:`CONTRACT_POINTS`;
the last two ("append", "clear") are checked only for backends that append
(:meth:`~fir_memory.FearMemory.append` does not raise
:class:`~fir_memory.NotSupportedError`, as it does for the oracle and for a backend
without ``append_features``).
"""

from __future__ import annotations

import os
import random
import re
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import torch

from fir_memory.checkpoint import load
from fir_memory.errors import (
    ArgumentTypeError,
    ConfigError,
    FirMemoryError,
    NotFittedError,
    NotSupportedError,
)
from fir_memory.fear_cache import FearCache
from fir_memory.memory import FearMemory, FitReport
from fir_memory.phobia import PhobiaDataset
from fir_memory.registry import backend_class, create, name_of, register_backend, unregister_backend
from fir_memory.specs import parse_spec
from fir_memory.testing.data import as_vectors, standard_phobia

CONTRACT_POINTS = (
    "create",
    "global RNG",
    "fit report",
    "fear of a batch",
    "one view",
    "empty batch",
    "batch order",
    "same seed",
    "checkpoint",
    "bad input",
    "better than chance",
    "append",
    "clear",
)
"""What :func:`check_backend` checks, by the name its errors give.

- create: ``fir_memory.create(name, **config)`` builds an instance of the backend's class.
- global RNG: creating, fitting, scoring, loading, appending and clearing leave Python's ``random``,
  NumPy's global RNG and torch's RNG as they were (a memory draws from its own seeded RNG).
- fit report: ``fit`` returns a :class:`~fir_memory.FitReport` of the backend, shots
  and held-out size as given.
- fear of a batch: a (B,) float32 array with values in [0, 1].
- one view: an observation without the batch axis gives a float, its fear in a batch.
- empty batch: a batch of 0 observations gives an empty float32 array.
- batch order: the fear of an observation does not depend on where it is in the batch.
- same seed: two fits with one seed give the same fear.
- checkpoint: ``save`` then ``fir_memory.load`` and ``Class.load`` give the same class,
  config and fear.
- bad input: refused with the library's errors (:class:`~fir_memory.FirMemoryError`
  subclasses): an unknown config field (naming it), fear before fit, observations of
  the wrong shape or values, fit on something that is not a dataset of both classes.
- better than chance: held-out balanced accuracy on phobia data at least
  ``min_balanced_accuracy`` (chance is 0.5).
- append (backends that append): a few held-out examples appended in pieces of uneven
  sizes (1, 4, 9 and 2, scoring between pieces) to the fitted memory as loaded from its
  checkpoint give the same fear, within :data:`ATOL`, as the same examples appended at
  once in the same order; the appends change the fear of some held-out view (the
  appended ones are among them: appends dropped or a cache left stale show); and
  ``size`` grows by the number appended (by at most that many, never shrinking, for a
  memory of bounded capacity: one that holds fewer examples than it was fitted on).
  The memories of this point and the next keep their fear cache
  (:mod:`fir_memory.fear_cache`) on, so that fear left stale by a change shows; the
  points before score with it off.
- clear (backends that append): after ``clear()`` the memory has ``size`` 0 and fear
  0.0 for every view, and the training examples appended to it alone (in pieces) give
  held-out balanced accuracy at least ``min_balanced_accuracy``.
"""

ATOL = 1e-5
"""Tolerance of comparisons of fear computed in different batches (float rounding)."""

APPEND_PIECES = (1, 4, 9, 2)
"""Sizes of the pieces the "append" and "clear" points append in (cycled), uneven on purpose."""


class ContractError(AssertionError):
    """A backend broke a point of the contract (an ``AssertionError``, so that pytest reports it as one).

    Attributes:
        point: the contract point broken, one of :data:`CONTRACT_POINTS`.
        backend: the backend's name.
    """

    def __init__(self, backend: str, point: str, detail: str) -> None:
        super().__init__(f"backend {backend!r} breaks the contract point {point!r}: {detail}")
        self.backend = backend
        self.point = point


def check_backend(
    backend: str | type[FearMemory],
    /,
    *,
    data: tuple[PhobiaDataset, PhobiaDataset] | None = None,
    seed: int = 0,
    min_balanced_accuracy: float = 0.55,
    **config: Any,
) -> None:
    """Check that a backend keeps the FearMemory contract (see :data:`CONTRACT_POINTS`).

    Args:
        backend: a registry name or spec (``"knn"``, ``"knn[k=3]"``), or a
            :class:`~fir_memory.FearMemory` subclass; a class not registered is registered
            for the check under a temporary name.
        data: (fitting data, held-out data); by default the standard phobia data of
            Empty rooms (64 shots per class, 256 per class held out), as flat float vectors
            when the memory's encoder is ``"vector"``.
        seed: the seed of the fits.
        min_balanced_accuracy: the held-out balanced accuracy the fitted memory must reach.
        **config: config fields for ``create`` (e.g. ``episodes=50`` for a quicker check).

    Raises:
        ContractError: the first point the backend breaks, named in the message.
    """
    with _registered(backend) as (name, cls):
        _Check(name, cls, config, data, seed, min_balanced_accuracy).run()


@contextmanager
def _registered(backend: str | type[FearMemory]) -> Iterator[tuple[str, type[FearMemory]]]:
    """The backend's name and class, registered under a temporary name while the check runs if need be."""
    if isinstance(backend, str):
        spec = parse_spec(backend)
        yield backend, backend_class(spec.name)
        return
    if not (isinstance(backend, type) and issubclass(backend, FearMemory)):
        raise ArgumentTypeError(
            f"check_backend takes a backend name or a FearMemory subclass, got {backend!r}"
        )
    name = name_of(backend)
    if name is not None:
        yield name, backend
        return
    name = "check-" + re.sub(r"[^a-z0-9_\-]", "-", backend.__name__.lower())
    register_backend(name, backend, override=True)
    try:
        yield name, backend
    finally:
        unregister_backend(name)


class _Check:
    """One run of the contract over one backend."""

    def __init__(
        self,
        name: str,
        cls: type[FearMemory],
        config: dict[str, Any],
        data: tuple[PhobiaDataset, PhobiaDataset] | None,
        seed: int,
        min_balanced_accuracy: float,
    ) -> None:
        self.name, self.cls, self.config, self.seed = name, cls, config, seed
        self.min_balanced_accuracy = min_balanced_accuracy
        self.data = data
        self.bounded = False  # whether the fitted memory holds fewer examples than it was fitted on

    def fail(self, point: str, detail: str) -> ContractError:
        return ContractError(self.name, point, detail)

    @contextmanager
    def point(self, point: str) -> Iterator[None]:
        """Run one point's checks: an unexpected exception fails that point."""
        try:
            yield
        except ContractError:
            raise
        except Exception as error:
            raise self.fail(point, f"raised {type(error).__name__}: {error}") from error

    def untouched_rng(self, phase: str, call: Callable[[], Any]) -> Any:
        """``call()``, failing "global RNG" if it moved random, numpy's or torch's global RNG."""
        before = _rng_state()
        result = call()
        moved = _rng_moved(before)
        if moved:
            raise self.fail("global RNG", f"{phase} changed the global RNG of {' and '.join(moved)}")
        return result

    def run(self) -> None:
        with self.point("create"):
            memory = self.untouched_rng("create", lambda: create(self.name, **self.config))
            if not isinstance(memory, self.cls):
                raise self.fail("create", f"create gave a {type(memory).__name__}, not a {self.cls.__name__}")
        memory.fear_cache.capacity = 0  # the points up to "append" check what the backend scores
        train, heldout = self.data or _default_data(memory)
        with self.point("fit report"):
            report = self.untouched_rng("fit", lambda: memory.fit(train, seed=self.seed, heldout=heldout))
            self.check_report(report, train, heldout)
        obs = heldout.obs
        with self.point("fear of a batch"):
            fear = self.untouched_rng("fear", lambda: memory.fear(obs))
            self.check_batch(fear, len(obs))
        with self.point("one view"):
            one = memory.fear(obs[0])
            if not isinstance(one, float):
                raise self.fail("one view", f"one observation gave a {type(one).__name__}, not a float")
            if abs(one - float(fear[0])) > ATOL:
                raise self.fail("one view", f"one observation's fear {one} differs from {fear[0]} in a batch")
        with self.point("empty batch"):
            empty = memory.fear(obs[:0])
            if not isinstance(empty, np.ndarray) or empty.shape != (0,) or empty.dtype != np.float32:
                raise self.fail(
                    "empty batch", f"a batch of 0 gave {_describe(empty)}, not an empty float32 array"
                )
        with self.point("batch order"):
            order = np.random.default_rng(0).permutation(len(obs))
            shuffled = memory.fear(obs[order])
            if not np.allclose(shuffled, fear[order], rtol=0, atol=ATOL):
                worst = float(np.abs(shuffled - fear[order]).max())
                raise self.fail("batch order", f"shuffling the batch changed fear by up to {worst:.3g}")
        with self.point("same seed"):
            again = create(self.name, **self.config)
            again.fit(train, seed=self.seed, heldout=heldout)
            repeated = again.fear(obs)
            if not np.allclose(repeated, fear, rtol=0, atol=1e-6):
                worst = float(np.abs(repeated - fear).max())
                raise self.fail(
                    "same seed", f"two fits with seed {self.seed} differ in fear by up to {worst:.3g}"
                )
        with self.point("checkpoint"):
            self.check_checkpoint(memory, obs, fear)
        with self.point("bad input"):
            self.check_bad_input(memory, train)
        with self.point("better than chance"):
            balanced = memory.balanced_accuracy(heldout)
            if not balanced >= self.min_balanced_accuracy:
                raise self.fail(
                    "better than chance",
                    f"held-out balanced accuracy {balanced:.3f} is below {self.min_balanced_accuracy} "
                    "(chance is 0.5)",
                )
        with self.point("append"):
            if not self.check_append(memory, train, heldout, fear):
                return  # the backend does not append: "append" and "clear" do not apply
        with self.point("clear"):
            self.check_clear(memory, train, heldout)

    def check_report(self, report: Any, train: PhobiaDataset, heldout: PhobiaDataset) -> None:
        if not isinstance(report, FitReport):
            raise self.fail("fit report", f"fit returned {_describe(report)}, not a FitReport")
        counts = train.counts
        expected = {"shots": min(counts.values()), "heldout_size": len(heldout)}
        got = {"shots": report.shots, "heldout_size": report.heldout_size}
        if got != expected:
            raise self.fail("fit report", f"the report says {got}, the data {expected}")

    def check_batch(self, fear: Any, size: int) -> None:
        if not isinstance(fear, np.ndarray) or fear.shape != (size,) or fear.dtype != np.float32:
            raise self.fail(
                "fear of a batch",
                f"a batch of {size} gave {_describe(fear)}, not a float32 array of shape ({size},)",
            )
        if not (np.isfinite(fear).all() and (fear >= 0).all() and (fear <= 1).all()):
            low, high = float(np.nanmin(fear)), float(np.nanmax(fear))
            raise self.fail("fear of a batch", f"fear must lie in [0, 1], found values in [{low}, {high}]")

    def check_checkpoint(self, memory: FearMemory, obs: np.ndarray, fear: np.ndarray) -> None:
        with tempfile.TemporaryDirectory() as folder:
            path = os.path.join(folder, "memory.safetensors")
            memory.save(path)
            for how, loader in (("fir_memory.load", load), (f"{self.cls.__name__}.load", self.cls.load)):
                loaded = self.untouched_rng(how, lambda loader=loader: loader(path))
                if type(loaded) is not self.cls:
                    raise self.fail(
                        "checkpoint", f"{how} gave a {type(loaded).__name__}, not a {self.cls.__name__}"
                    )
                if loaded.config != memory.config:
                    raise self.fail("checkpoint", f"{how} gave config {loaded.config}, saved {memory.config}")
                reloaded = loaded.fear(obs)
                if not np.array_equal(reloaded, fear):
                    worst = float(np.abs(reloaded - fear).max())
                    raise self.fail("checkpoint", f"after {how} fear differs by up to {worst:.3g}")

    def check_append(
        self, memory: FearMemory, train: PhobiaDataset, heldout: PhobiaDataset, fitted: np.ndarray
    ) -> bool:
        """The "append" point; False if the backend does not append (NotSupportedError)."""
        if not memory.requires_fit:
            return False
        count = min(sum(APPEND_PIECES), len(heldout))
        extra = heldout.subset(np.random.default_rng(self.seed).permutation(len(heldout))[:count])
        obs = heldout.obs
        with tempfile.TemporaryDirectory() as folder:
            path = os.path.join(folder, "memory.safetensors")
            memory.save(path)
            pieces, once = load(path), load(path)
        before = pieces.size
        self.bounded = memory.size < len(train)
        try:
            self.untouched_rng("append", lambda: pieces.append(extra.obs[:1], extra.labels[:1]))
        except NotSupportedError:
            return False
        pieces.fear(obs[:2])
        start, turn = 1, 1
        while start < count:
            stop = start + APPEND_PIECES[turn % len(APPEND_PIECES)]
            piece = extra.subset(np.arange(start, min(stop, count)))
            self.untouched_rng("append", lambda piece=piece: pieces.append(piece.obs, piece.labels))
            pieces.fear(obs[:2])  # scored between pieces: whatever the backend caches is built
            start, turn = stop, turn + 1
        once.append(extra.obs, extra.labels)
        self.check_growth("append", "appended in pieces", before, pieces.size, count)
        self.check_growth("append", "appended at once", before, once.size, count)
        if pieces.size != once.size:
            raise self.fail(
                "append", f"appending in pieces gave size {pieces.size}, appending at once {once.size}"
            )
        in_pieces, at_once = pieces.fear(obs), once.fear(obs)
        self.check_batch(in_pieces, len(obs))
        if np.array_equal(in_pieces, fitted) or np.array_equal(at_once, fitted):
            raise self.fail(
                "append",
                f"appending {count} examples (held-out views among them) changed no fear of a held-out "
                "view: were they stored, or was a cache left stale?",
            )
        if not np.allclose(in_pieces, at_once, rtol=0, atol=ATOL):
            worst = float(np.abs(in_pieces - at_once).max())
            raise self.fail(
                "append",
                f"{count} examples appended in pieces of {APPEND_PIECES} give fear that differs by up to "
                f"{worst:.3g} from the same examples appended at once",
            )
        return True

    def check_clear(self, memory: FearMemory, train: PhobiaDataset, heldout: PhobiaDataset) -> None:
        memory.fear_cache = FearCache()
        memory.fear(heldout.obs)  # cached: a clear that left the cache stale would show below
        self.untouched_rng("clear", memory.clear)
        if memory.size != 0:
            raise self.fail("clear", f"after clear() the memory has size {memory.size}, not 0")
        fear = memory.fear(heldout.obs)
        if fear.any():
            raise self.fail("clear", f"after clear() fear is up to {float(fear.max()):.3g}, not 0.0")
        start, turn = 0, 0
        while start < len(train):  # as experience arrives: a few examples at a time
            stop = start + APPEND_PIECES[turn % len(APPEND_PIECES)]
            memory.append(train.obs[start:stop], train.labels[start:stop])
            start, turn = stop, turn + 1
        self.check_growth("clear", "appended to a cleared memory", 0, memory.size, len(train))
        balanced = memory.balanced_accuracy(heldout)
        if not balanced >= self.min_balanced_accuracy:
            raise self.fail(
                "clear",
                f"a cleared memory given the training examples by appends has held-out balanced accuracy "
                f"{balanced:.3f}, below {self.min_balanced_accuracy} (chance is 0.5)",
            )

    def check_growth(self, point: str, what: str, before: int, after: int, count: int) -> None:
        """``size`` grew by ``count`` (by at most that, never shrinking, for a memory of bounded capacity)."""
        if after == before + count or (self.bounded and before <= after <= before + count):
            return
        raise self.fail(
            point, f"{count} examples {what} took size from {before} to {after}, not {before + count}"
        )

    def check_bad_input(self, memory: FearMemory, train: PhobiaDataset) -> None:
        try:
            create(self.name, **self.config, no_such_field=1)
        except ConfigError as error:
            if error.field != "no_such_field":
                raise self.fail(
                    "bad input", f"an unknown config field gave ConfigError.field {error.field!r}"
                ) from None
        except Exception as error:
            raise self.fail(
                "bad input", f"an unknown config field raised {type(error).__name__}: {error}"
            ) from None
        else:
            raise self.fail("bad input", "create accepted a config field that does not exist")
        if memory.requires_fit:
            fresh = create(self.name, **self.config)
            self.refused("fear before fit", lambda: fresh.fear(train.obs[:2]), NotFittedError)
        shape, values = _bad_observations(memory)
        self.refused("observations of the wrong shape", lambda: memory.fear(shape))
        self.refused("observations of bad values", lambda: memory.fear(values))
        self.refused(
            "fit on an array, not a dataset", lambda: create(self.name, **self.config).fit(train.obs)
        )
        one_class = train.subset(train.labels == 0)
        self.refused("fit on one class", lambda: create(self.name, **self.config).fit(one_class))

    def refused(self, what: str, call: Callable[[], Any], kind: type[Exception] = FirMemoryError) -> None:
        try:
            call()
        except kind:
            return
        except Exception as error:
            raise self.fail(
                "bad input", f"{what} raised {type(error).__name__} ({error}), not a {kind.__name__}"
            ) from None
        raise self.fail("bad input", f"{what} was accepted; expected a {kind.__name__}")


def _default_data(memory: FearMemory) -> tuple[PhobiaDataset, PhobiaDataset]:
    train, heldout = standard_phobia()
    if memory.config.encoder == "vector":
        return as_vectors(train), as_vectors(heldout)
    return train, heldout


def _bad_observations(memory: FearMemory) -> tuple[np.ndarray, np.ndarray]:
    """Observations of the wrong shape, and of the right shape with values the encoder must refuse."""
    if memory.config.encoder == "minigrid":
        return np.zeros((2, 5, 5, 3), dtype=np.uint8), np.full((2, 7, 7, 3), 255, dtype=np.uint8)
    width = memory.encoder.feature_dim or 4
    values = np.zeros((2, width), dtype=np.float32)
    values[1, 0] = np.nan
    return np.zeros((2, 3, width), dtype=np.float32), values


def _rng_state() -> tuple[Any, Any, torch.Tensor]:
    return random.getstate(), np.random.get_state(), torch.get_rng_state()


def _rng_moved(before: tuple[Any, Any, torch.Tensor]) -> list[str]:
    python, numpy, torch_state = _rng_state()
    moved = []
    if python != before[0]:
        moved.append("Python's random")
    if not (
        numpy[0] == before[1][0] and np.array_equal(numpy[1], before[1][1]) and numpy[2:] == before[1][2:]
    ):
        moved.append("numpy (np.random)")
    if not torch.equal(torch_state, before[2]):
        moved.append("torch")
    return moved


def _describe(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return f"a {value.dtype} array of shape {value.shape}"
    return f"a {type(value).__name__}"
