"""The results store: one SQLite file, one row per finished cell, committed at once.

A cell is written only when it has finished, in a single transaction, so a run
that is stopped (Ctrl-C, SIGKILL, power loss) loses at most the cells that were
running; rerunning the same grid skips every stored key. A key is never
overwritten: storing it twice is an error.
"""

from __future__ import annotations

import json
import os
import sqlite3
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from fir_eval.cell import CellResult
from fir_eval.grid import Cell

SCHEMA_VERSION = 1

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
"""


class StoreError(RuntimeError):
    """The file is not a fir-eval results store, or a key was stored twice."""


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
        path: the database file; its folder is created if needed.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = os.fspath(path)
        folder = os.path.dirname(os.path.abspath(self.path))
        os.makedirs(folder, exist_ok=True)
        try:
            self._db = sqlite3.connect(self.path, timeout=60)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.executescript(_SCHEMA)
            row = self._db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        except sqlite3.DatabaseError as error:
            raise StoreError(f"{self.path!r} is not a fir-eval results store: {error}") from error
        if row is None:
            with self._db:
                self._db.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
        elif row[0] != str(SCHEMA_VERSION):
            raise StoreError(
                f"{self.path!r} has schema version {row[0]}; this fir-eval reads {SCHEMA_VERSION}"
            )

    def close(self) -> None:
        """Close the connection."""
        self._db.close()

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def done_keys(self) -> set[str]:
        """Keys of every stored cell."""
        return {key for (key,) in self._db.execute("SELECT key FROM cells")}

    def put(self, cell: Cell, result: CellResult, *, run_id: str) -> None:
        """Store one finished cell and commit at once."""
        values = (
            cell.key,
            cell.config.experiment_id,
            cell.preset,
            cell.condition.label,
            cell.condition.backend,
            cell.env_id,
            cell.seed,
            json.dumps(cell.config.to_dict(), sort_keys=True),
            json.dumps(cell.condition.resolved, sort_keys=True),
            json.dumps(result.metrics),
            json.dumps(result.curves),
            json.dumps(result.fit_report) if result.fit_report is not None else None,
            json.dumps(result.versions, sort_keys=True),
            result.wall_seconds,
            result.worker,
            run_id,
            time.time(),
        )
        try:
            with self._db:
                self._db.execute(f"INSERT INTO cells VALUES ({', '.join('?' * len(values))})", values)
        except sqlite3.IntegrityError as error:
            raise StoreError(f"cell {cell.label} ({cell.key[:12]}) is already stored") from error

    def rows(self, *, experiment: str | None = None, preset: str | None = None) -> list[Row]:
        """Stored cells, optionally of one experiment or preset, in the order they finished."""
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
        return list(self._iterate(query + " ORDER BY finished_at", args))

    def experiments(self) -> list[tuple[str, str, int, float]]:
        """(experiment, preset, cells, last finished) of every stored experiment, newest last."""
        return list(
            self._db.execute(
                "SELECT experiment, preset, COUNT(*), MAX(finished_at) FROM cells "
                "GROUP BY experiment, preset ORDER BY MAX(finished_at)"
            )
        )

    def _iterate(self, query: str, args: list[Any]) -> Iterator[Row]:
        for values in self._db.execute(query, args):
            (key, experiment, preset, condition, backend, env_id, seed, config, backend_config,
             metrics, curves, fit_report, versions, wall, worker, run_id, finished) = values  # fmt: skip
            yield Row(
                key, experiment, preset, condition, backend, env_id, seed,
                json.loads(config), json.loads(backend_config), json.loads(metrics), json.loads(curves),
                json.loads(fit_report) if fit_report else None, json.loads(versions), wall, worker, run_id,
                finished,
            )  # fmt: skip
