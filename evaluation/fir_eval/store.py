"""The results store: one SQLite file, one row per finished cell, committed at once.

A cell is written only when it has finished, in a single transaction, so a run
that is stopped (Ctrl-C, SIGKILL, power loss) loses at most the cells that were
running; rerunning the same grid skips every stored key. A key is never
overwritten: storing it twice is an error.

Several runs may share a store. Each claims a cell (:meth:`ResultStore.claim`)
just before running it, so two ``fir-eval run`` processes on one store split the
grid between them instead of running every cell twice. A claim lives as long as
the run that took it: on this host while its process is alive, anywhere while it
keeps its heartbeat fresh (:meth:`ResultStore.keep_alive`); the claims of a run
that was killed are taken over.

A store opened ``readonly`` (reports, plots, listings) is never written, never
created, and works on a file the user may not write; one opened for writing is
checked to be writable at once, before any cell runs. A stored row that cannot be
read (damaged JSON, wrong types, a ``total_steps`` that is not a whole number, curve points
that are not numbers) is skipped and listed in
:attr:`ResultStore.corrupt` by its key, rather than failing the whole read; a
value that is not finite (NaN, infinity) is never stored. A damaged page or a missing
table is one :class:`StoreError` naming the store.

A cell that finished while the disk was full (the write is tried twice) is not
lost: its result is written beside the store, to ``STORE.unsaved/KEY.json``, the
run stops with one error that names that file and gives up its claims, and the
next run on the store stores that result instead of training the cell again.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import math
import os
import socket
import sqlite3
import threading
import time
import urllib.parse
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from fir_memory.errors import FirMemoryError

if TYPE_CHECKING:  # the trainer's side: a store that is only read never imports it
    from fir_eval.cell import CellResult
    from fir_eval.grid import Cell

SCHEMA_VERSION = 1

HEARTBEAT_SECONDS = 30.0
"""How often a running grid refreshes its claims."""
STALE_SECONDS = 300.0
"""A claim whose heartbeat is older than this is taken over (its run has died or hangs)."""

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS cells (
    key TEXT PRIMARY KEY,
    experiment TEXT NOT NULL,
    preset TEXT NOT NULL,
    condition TEXT NOT NULL,
    backend TEXT,
    env_id TEXT NOT NULL,
    seed INTEGER NOT NULL,
    config TEXT NOT NULL,
    backend_config TEXT NOT NULL,
    metrics TEXT NOT NULL,
    curves TEXT NOT NULL,
    fit_report TEXT,
    versions TEXT NOT NULL,
    wall_seconds REAL NOT NULL,
    worker TEXT NOT NULL,
    run_id TEXT NOT NULL,
    finished_at REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS cells_experiment ON cells (experiment);
CREATE TABLE IF NOT EXISTS claims (
    key TEXT PRIMARY KEY,
    run_id TEXT NOT NULL,
    host TEXT NOT NULL,
    pid INTEGER NOT NULL,
    heartbeat REAL NOT NULL
);
"""


class StoreError(FirMemoryError, RuntimeError):
    """The file is not a fir-eval results store, cannot be written, or a key was stored twice.

    A :class:`~fir_memory.errors.FirMemoryError` like every error of the library, and a
    ``RuntimeError`` as it always was.
    """


class StoreFullError(StoreError):
    """The disk (or quota) holding the store is full: a finished cell could not be written."""


_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


def is_full(error: BaseException) -> bool:
    """Whether ``error`` says that the disk or quota is full (an ``OSError`` or sqlite's own message)."""
    if isinstance(error, StoreFullError):
        return True
    if isinstance(error, OSError):
        return error.errno in _FULL
    return isinstance(error, sqlite3.OperationalError) and "full" in str(error).lower()


@dataclass(frozen=True)
class Row:
    """One stored cell."""

    key: str
    experiment: str
    preset: str
    condition: str
    backend: str | None
    env_id: str
    seed: int
    config: dict[str, Any]
    backend_config: dict[str, Any]
    metrics: dict[str, Any]
    curves: list[dict[str, Any]]
    fit_report: dict[str, Any] | None
    versions: dict[str, str]
    wall_seconds: float
    worker: str
    run_id: str
    finished_at: float


class ResultStore:
    """An SQLite results store.

    Args:
        path: the database file. Opened for writing, it (and its folder) is created if
            needed and a test write is made at once, so a store that cannot be written
            is refused before any work. Opened ``readonly``, it must exist and is never
            written.
        readonly: open for reading only (reports, plots, listings).

    Raises:
        StoreError: the file is not a results store, is of another schema version, does
            not exist (``readonly``) or cannot be written (otherwise).
    """

    def __init__(self, path: str | os.PathLike[str], *, readonly: bool = False) -> None:
        self.path = os.fspath(path)
        self.readonly = readonly
        self.corrupt: list[tuple[str, str]] = []
        """(key, what is wrong) of every stored row that the last read skipped."""
        if os.path.isdir(self.path):
            raise StoreError(f"{self.path!r} is a folder; give the path of the results store file")
        if readonly:
            self._db = self._open_readonly()
        else:
            self._db = self._open_writable()
        try:
            row = self._db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        except sqlite3.DatabaseError as error:
            self._db.close()
            raise StoreError(f"{self.path!r} is not a fir-eval results store: {error}") from error
        if row is None and not readonly:
            with self._db:
                self._db.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
        elif row is None or row[0] != str(SCHEMA_VERSION):
            self._db.close()
            found = "no schema version" if row is None else f"schema version {row[0]}"
            raise StoreError(f"{self.path!r} has {found}; this fir-eval reads {SCHEMA_VERSION}")

    def _open_writable(self) -> sqlite3.Connection:
        folder = os.path.dirname(os.path.abspath(self.path))
        try:
            os.makedirs(folder, exist_ok=True)
        except OSError as error:
            raise StoreError(
                f"cannot create the folder of the results store {self.path!r}: {error}"
            ) from error
        try:
            db = sqlite3.connect(self.path, timeout=60)
        except sqlite3.Error as error:
            raise StoreError(f"cannot open the results store {self.path!r}: {error}") from error
        try:
            db.execute("PRAGMA journal_mode=WAL")
            db.executescript(_SCHEMA)
            # A write now, not after the first cell has trained for an hour.
            with db:
                db.execute("DELETE FROM meta WHERE key = 'write_check'")
                db.execute("INSERT INTO meta VALUES ('write_check', ?)", (repr(time.time()),))
        except sqlite3.OperationalError as error:
            db.close()
            text = str(error)
            if "readonly" in text or "unable to open" in text or "read-only" in text:
                raise StoreError(
                    f"the results store {self.path!r} cannot be written ({text}); make it and its folder "
                    "writable, or give another --store"
                ) from error
            raise StoreError(f"{self.path!r} is not a fir-eval results store: {error}") from error
        except sqlite3.DatabaseError as error:
            db.close()
            raise StoreError(f"{self.path!r} is not a fir-eval results store: {error}") from error
        return db

    def _open_readonly(self) -> sqlite3.Connection:
        if not os.path.isfile(self.path):
            raise StoreError(f"no results store at {self.path!r}")
        uri = "file:" + urllib.parse.quote(os.path.abspath(self.path))
        try:
            return _connect_and_probe(uri + "?mode=ro")
        except sqlite3.OperationalError:
            # A WAL store in a folder we may not write: read it as an immutable file.
            try:
                return _connect_and_probe(uri + "?mode=ro&immutable=1")
            except sqlite3.DatabaseError as error:
                raise StoreError(f"cannot read the results store {self.path!r}: {error}") from error
        except sqlite3.DatabaseError as error:
            raise StoreError(f"{self.path!r} is not a fir-eval results store: {error}") from error

    def close(self) -> None:
        """Close the connection."""
        self._db.close()

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def done_keys(self) -> set[str]:
        """Keys of every stored cell."""
        with self._reading():
            return {key for (key,) in self._db.execute("SELECT key FROM cells")}

    @contextmanager
    def _reading(self) -> Iterator[None]:
        """Turn sqlite's errors on a read (a damaged page, a missing table) into one :class:`StoreError`."""
        try:
            yield
        except sqlite3.DatabaseError as error:
            text = str(error)
            if "no such table" in text:
                raise StoreError(
                    f"{self.path!r} is not a complete fir-eval results store: {text} (expected the tables "
                    "meta, cells and claims)"
                ) from error
            raise StoreError(
                f"cannot read the results store {self.path!r}: {text} (the file is damaged; restore it from "
                "a copy, or give another --store)"
            ) from error

    def put(self, cell: Cell, result: CellResult, *, run_id: str) -> None:
        """Store one finished cell and commit at once.

        Raises:
            StoreError: the key is already stored, or the result holds a value that is not
                finite (NaN or infinity), which is never stored as a valid cell.
        """
        try:
            payload = [
                json.dumps(cell.config.to_dict(), sort_keys=True, allow_nan=False),
                json.dumps(cell.condition.resolved, sort_keys=True, allow_nan=False),
                json.dumps(result.metrics, allow_nan=False),
                json.dumps(result.curves, allow_nan=False),
                json.dumps(result.fit_report, allow_nan=False) if result.fit_report is not None else None,
                json.dumps(result.versions, sort_keys=True, allow_nan=False),
            ]
        except ValueError as error:
            from fir_eval.cell import find_non_finite

            raise StoreError(
                f"cell {cell.label} ({cell.key[:12]}) was not stored: its result holds a value that is not "
                f"finite ({find_non_finite(result) or error})"
            ) from error
        if not math.isfinite(result.wall_seconds):
            raise StoreError(
                f"cell {cell.label} ({cell.key[:12]}) was not stored: wall_seconds is not finite"
            )
        values = (
            cell.key,
            cell.config.experiment_id,
            cell.preset,
            cell.condition.label,
            cell.condition.backend,
            cell.env_id,
            cell.seed,
            *payload,
            result.wall_seconds,
            result.worker,
            run_id,
            time.time(),
        )
        try:
            with self._db:
                self._db.execute(f"INSERT INTO cells VALUES ({', '.join('?' * len(values))})", values)
                self._db.execute("DELETE FROM claims WHERE key = ?", (cell.key,))
        except sqlite3.IntegrityError as error:
            raise StoreError(f"cell {cell.label} ({cell.key[:12]}) is already stored") from error
        except (sqlite3.OperationalError, OSError) as error:
            if is_full(error):
                raise StoreFullError(
                    f"cell {cell.label} ({cell.key[:12]}) was not stored: the disk holding {self.path!r} is "
                    f"full ({error})"
                ) from error
            raise

    # -- results that could not be stored (a full disk) -------------------------------------

    @property
    def unsaved_folder(self) -> str:
        """Where results that could not be stored wait, one JSON file per cell key: beside the store."""
        return self.path + ".unsaved"

    def save_unsaved(self, cell: Cell, result: CellResult) -> str:
        """Write a finished cell's result beside the store, as JSON, for the next run to store.

        Returns:
            The file's path.

        Raises:
            OSError: it could not be written either.
        """
        os.makedirs(self.unsaved_folder, exist_ok=True)
        path = os.path.join(self.unsaved_folder, f"{cell.key}.json")
        record = {"key": cell.key, "cell": cell.label, "result": dataclasses.asdict(result)}
        partial = path + ".partial"
        try:
            with open(partial, "w") as handle:
                json.dump(record, handle, allow_nan=False)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(partial, path)
        except BaseException:
            with _quietly():
                os.remove(partial)
            raise
        return path

    def unsaved(self, key: str) -> tuple[str, CellResult] | None:
        """The result of cell ``key`` that a run could not store (its path and result), if there is one."""
        from fir_eval.cell import CellResult

        path = os.path.join(self.unsaved_folder, f"{key}.json")
        if not os.path.isfile(path):
            return None
        try:
            with open(path) as handle:
                record = json.load(handle)
            return path, CellResult(**record["result"])
        except (OSError, ValueError, TypeError, KeyError) as error:
            raise StoreError(
                f"cannot read the unsaved result {path!r} ({type(error).__name__}: {error}); delete it to "
                "run its cell again"
            ) from error

    # -- claims: several runs on one store ------------------------------------------------

    def claim(self, key: str, run_id: str) -> bool:
        """Claim a cell for ``run_id`` unless it is stored or another live run holds it.

        Returns:
            True if the cell is now this run's to run (a claim of a dead run is taken over).
        """
        host, pid, now = socket.gethostname(), os.getpid(), time.time()
        with self._immediate():
            if self._db.execute("SELECT 1 FROM cells WHERE key = ?", (key,)).fetchone():
                return False
            held = self._db.execute(
                "SELECT run_id, host, pid, heartbeat FROM claims WHERE key = ?", (key,)
            ).fetchone()
            if held is not None and held[0] != run_id and _alive(*held[1:], now=now):
                return False
            self._db.execute(
                "INSERT OR REPLACE INTO claims VALUES (?, ?, ?, ?, ?)", (key, run_id, host, pid, now)
            )
        return True

    def release(self, key: str, run_id: str) -> None:
        """Give up ``run_id``'s claim of a cell (it failed, or the run stops)."""
        with self._db:
            self._db.execute("DELETE FROM claims WHERE key = ? AND run_id = ?", (key, run_id))

    def release_all(self, run_id: str) -> None:
        """Give up every claim of ``run_id``."""
        with self._db:
            self._db.execute("DELETE FROM claims WHERE run_id = ?", (run_id,))

    @contextmanager
    def keep_alive(self, run_id: str, every: float = HEARTBEAT_SECONDS) -> Iterator[None]:
        """Refresh ``run_id``'s claims every ``every`` seconds while inside (a thread, its own connection)."""
        stop = threading.Event()

        def beat() -> None:
            db = sqlite3.connect(self.path, timeout=60)
            try:
                while not stop.wait(every):
                    try:
                        with db:
                            db.execute(
                                "UPDATE claims SET heartbeat = ? WHERE run_id = ?", (time.time(), run_id)
                            )
                    except sqlite3.Error:
                        pass  # a busy store: the next beat will do
            finally:
                db.close()

        thread = threading.Thread(target=beat, name="fir-eval-claims", daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join(timeout=5)

    @contextmanager
    def _immediate(self) -> Iterator[None]:
        """A write transaction taken at once, so two runs cannot claim one cell."""
        self._db.execute("BEGIN IMMEDIATE")
        try:
            yield
        except BaseException:
            self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    # -- reading ---------------------------------------------------------------------------

    def rows(self, *, experiment: str | None = None, preset: str | None = None) -> list[Row]:
        """Stored cells, optionally of one experiment or preset, in the order they finished.

        A row that cannot be read is skipped and listed in :attr:`corrupt`.
        """
        query, args = "SELECT * FROM cells", []
        clauses = []
        if experiment is not None:
            clauses.append("experiment = ?")
            args.append(experiment)
        if preset is not None:
            clauses.append("preset = ?")
            args.append(preset)
        if clauses:
            query += " WHERE " + " AND ".join(clauses)
        self.corrupt = []
        with self._reading():
            return list(self._iterate(query + " ORDER BY finished_at", args))

    def experiments(self) -> list[tuple[str, str, int, float]]:
        """(experiment, preset, cells, last finished) of every stored experiment, newest last."""
        with self._reading():
            return list(
                self._db.execute(
                    "SELECT experiment, preset, COUNT(*), MAX(finished_at) FROM cells "
                    "GROUP BY experiment, preset ORDER BY MAX(finished_at)"
                )
            )

    def _iterate(self, query: str, args: list[Any]) -> Iterator[Row]:
        for values in self._db.execute(query, args):
            try:
                yield _row(values)
            except (ValueError, TypeError, RecursionError) as error:
                self.corrupt.append((str(values[0]), f"{type(error).__name__}: {error}"))


def _row(values: tuple[Any, ...]) -> Row:
    """A :class:`Row` from the database's values, every field checked for its type."""
    (key, experiment, preset, condition, backend, env_id, seed, config, backend_config,
     metrics, curves, fit_report, versions, wall, worker, run_id, finished) = values  # fmt: skip
    for name, value in (("key", key), ("experiment", experiment), ("preset", preset),
                        ("condition", condition), ("env_id", env_id), ("worker", worker),
                        ("run_id", run_id)):  # fmt: skip
        _expect(isinstance(value, str), name, "text", value)
    _expect(backend is None or isinstance(backend, str), "backend", "text or NULL", backend)
    _expect(isinstance(seed, int), "seed", "an integer", seed)
    for name, value in (("wall_seconds", wall), ("finished_at", finished)):
        _expect(isinstance(value, (int, float)) and math.isfinite(value), name, "a finite number", value)
    decoded = {}
    for name, text, kind in (("config", config, dict), ("backend_config", backend_config, dict),
                             ("metrics", metrics, dict), ("curves", curves, list),
                             ("versions", versions, dict)):  # fmt: skip
        decoded[name] = _json(name, text, kind)
    report = None if fit_report in (None, "") else _json("fit_report", fit_report, dict)
    _check_config(decoded["config"])
    _check_curves(decoded["curves"])
    return Row(
        key, experiment, preset, condition, backend, env_id, seed,
        decoded["config"], decoded["backend_config"], decoded["metrics"], decoded["curves"],
        report, decoded["versions"], float(wall), worker, run_id, float(finished),
    )  # fmt: skip


def _json(name: str, text: Any, kind: type) -> Any:
    _expect(isinstance(text, str), name, "JSON text", text)
    value = json.loads(text)
    _expect(isinstance(value, kind), name, f"a JSON {'object' if kind is dict else 'array'}", value)
    return value


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_config(config: dict[str, Any]) -> None:
    """The stored EvalConfig: JSON scalars, and a whole ``total_steps`` > 0 (reports size budgets by it)."""
    for name, value in config.items():
        _expect(
            value is None or isinstance(value, (str, int, float, bool)),
            f"config.{name}",
            "a JSON scalar",
            value,
        )
    if "total_steps" in config:
        steps = config["total_steps"]
        _expect(isinstance(steps, int) and not isinstance(steps, bool) and steps > 0,
                "config.total_steps", "a whole number > 0", steps)  # fmt: skip


def _check_curves(curves: list[Any]) -> None:
    """Curve points: objects with a whole ``step``, every other value a finite number or null."""
    for index, point in enumerate(curves):
        _expect(isinstance(point, dict), f"curves[{index}]", "a JSON object", point)
        step = point.get("step")
        _expect(
            isinstance(step, int) and not isinstance(step, bool),
            f"curves[{index}].step",
            "a whole number",
            step,
        )
        for name, value in point.items():
            _expect(
                value is None or _number(value), f"curves[{index}].{name}", "a finite number or null", value
            )


def _expect(ok: bool, name: str, what: str, value: Any) -> None:
    if not ok:
        shown = repr(value)
        raise ValueError(f"{name} must be {what}, got {shown[:60] + '...' if len(shown) > 60 else shown}")


@contextmanager
def _quietly() -> Iterator[None]:
    try:
        yield
    except OSError:
        pass


def _connect_and_probe(uri: str) -> sqlite3.Connection:
    db = sqlite3.connect(uri, uri=True, timeout=60)
    try:
        db.execute("SELECT 1 FROM sqlite_master LIMIT 1").fetchall()
    except sqlite3.DatabaseError:
        db.close()
        raise
    return db


def _alive(host: str, pid: int, heartbeat: float, *, now: float) -> bool:
    """Whether the run behind a claim still runs: fresh heartbeat, and on this host a live process."""
    if now - heartbeat > STALE_SECONDS:
        return False
    if host != socket.gethostname():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    try:
        with open(f"/proc/{pid}/stat") as handle:  # a zombie is dead
            return handle.read().rpartition(")")[2].split()[0] not in ("Z", "X")
    except OSError:
        return True
