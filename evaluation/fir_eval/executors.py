"""Running the cells of a grid: in this process, in a local process pool, or on Ray.

Every executor hands each finished cell back to the driver process, which alone
writes the store, so all three give the same rows for the same cells. Executors
take their cells one at a time from an iterator, as workers free up: the driver
claims each cell in the store just before it starts (see
:meth:`fir_eval.store.ResultStore.claim`), which is how several runs on one store
split a grid.

Pool workers die with the driver. Each arms ``PR_SET_PDEATHSIG`` on Linux (the
kernel kills it when the driver dies, SIGKILL included) and, everywhere, watches
its parent from a thread and exits once it has been orphaned; a driver that stops
on an exception (Ctrl-C) terminates its workers itself.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sqlite3
import sys
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any

from tqdm.auto import tqdm

from fir_eval.cell import CellResult, run_cell
from fir_eval.grid import Cell
from fir_eval.store import ResultStore, StoreError, StoreFullError, is_full
from fir_memory.workers import use_one_thread

Outcome = tuple[CellResult | None, str | None]
"""A cell's result, or None and the error's traceback."""
OnFinish = Callable[[Cell, Outcome], None]
Task = Callable[[Cell], Outcome]
"""What a worker runs for each cell (a module-level function, so that it pickles)."""

FULL_RETRY_SECONDS = 5.0
"""How long the driver waits before it tries once more to store a cell on a full disk."""

_PR_SET_PDEATHSIG = 1
_PARENT_POLL_SECONDS = 1.0


def run_cell_safely(cell: Cell) -> Outcome:
    """Run a cell and turn any exception into its traceback text (picklable across processes)."""
    try:
        return run_cell(cell), None
    except Exception:  # a failing cell must not stop the others
        return None, traceback.format_exc()


def watch_parent(parent: int) -> None:
    """Make this (worker) process die with ``parent`` and run torch on one thread: a pool initializer.

    On Linux the kernel sends SIGKILL when the parent dies (``PR_SET_PDEATHSIG``);
    on every platform a daemon thread checks once a second whether this process has
    been orphaned (its parent is no longer ``parent``) and exits if so.

    Args:
        parent: the driver's process id.
    """
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watching thread below still works
    if os.getppid() != parent:  # the driver died before the signal was armed
        os._exit(1)
    use_one_thread()  # each worker runs one cell at a time: parallelism comes from the workers

    def poll() -> None:
        while True:
            time.sleep(_PARENT_POLL_SECONDS)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=poll, name="fir-eval-parent-watch", daemon=True).start()


class SerialExecutor:
    """Runs cells one after another in this process."""

    def __init__(self, task: Task = run_cell_safely) -> None:
        self.task = task

    def run(self, cells: Iterable[Cell], on_start: Callable[[Cell], None], on_finish: OnFinish) -> None:
        for cell in cells:
            on_start(cell)
            on_finish(cell, self.task(cell))


class ProcessExecutor:
    """Runs cells in a pool of ``workers`` fresh (spawned) processes on this machine.

    At most ``workers`` cells are in flight; the next is taken from the iterator when
    one finishes. A worker that dies (out of memory, killed) fails its cell; the pool
    is then replaced for the cells after it.

    Args:
        workers: processes.
        task: what a worker runs per cell (module-level, picklable).
    """

    def __init__(self, workers: int, task: Task = run_cell_safely) -> None:
        self.workers = workers
        self.task = task

    def _pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=watch_parent,
            initargs=(os.getpid(),),
        )

    def run(self, cells: Iterable[Cell], on_start: Callable[[Cell], None], on_finish: OnFinish) -> None:
        source: Iterator[Cell] = iter(cells)
        pool = self._pool()
        pending: dict[Future[Outcome], Cell] = {}
        finished_cleanly = False

        def submit_next() -> None:
            nonlocal pool
            cell = next(source, None)
            if cell is None:
                return
            try:
                future = pool.submit(self.task, cell)
            except BrokenProcessPool:  # a worker died earlier: a fresh pool for the rest
                pool.shutdown(wait=False, cancel_futures=True)
                pool = self._pool()
                future = pool.submit(self.task, cell)
            on_start(cell)
            pending[future] = cell

        try:
            for _ in range(self.workers):
                submit_next()
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    cell = pending.pop(future)
                    try:
                        outcome = future.result()
                    except Exception:  # the worker process itself died
                        outcome = (None, traceback.format_exc())
                    on_finish(cell, outcome)
                    submit_next()
            finished_cleanly = True
        finally:
            if not finished_cleanly:  # Ctrl-C or an error in the driver: stop the workers now
                _terminate_workers(pool)
            pool.shutdown(wait=finished_cleanly, cancel_futures=True)


def _terminate_workers(pool: ProcessPoolExecutor) -> None:
    processes = getattr(pool, "_processes", None) or {}
    for process in list(processes.values()):
        try:
            process.terminate()
        except (OSError, ValueError):
            pass


class RayExecutor:
    """Runs cells as Ray tasks, one CPU each.

    Args:
        address: a running cluster's address (e.g. ``ray://host:10001`` or ``auto``);
            None starts a local instance with ``workers`` CPUs.
        workers: CPUs of a local instance.
        task: what a task runs per cell.
    """

    def __init__(self, address: str | None, workers: int, task: Task = run_cell_safely) -> None:
        self.address = address
        self.workers = workers
        self.task = task

    def run(self, cells: Iterable[Cell], on_start: Callable[[Cell], None], on_finish: OnFinish) -> None:
        try:
            import ray
        except ImportError as error:
            raise ImportError("the Ray executor needs Ray: pip install 'fir-memory-eval[ray]'") from error
        started_here = not ray.is_initialized()
        if started_here:
            options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if self.address is None:
                options["num_cpus"] = self.workers
            ray.init(address=self.address, **options)
        try:
            task = ray.remote(num_cpus=1)(self.task)
            slots = max(self.workers, int(ray.cluster_resources().get("CPU", self.workers)))
            source: Iterator[Cell] = iter(cells)
            pending: dict[Any, Cell] = {}

            def submit_next() -> None:
                cell = next(source, None)
                if cell is not None:
                    on_start(cell)
                    pending[task.remote(cell)] = cell

            for _ in range(slots):
                submit_next()
            while pending:
                finished, _ = ray.wait(list(pending), num_returns=1)
                cell = pending.pop(finished[0])
                try:
                    outcome = ray.get(finished[0])
                except Exception:
                    outcome = (None, traceback.format_exc())
                on_finish(cell, outcome)
                submit_next()
        finally:
            if started_here:
                ray.shutdown()


@dataclass
class RunSummary:
    """What :func:`run_grid` did."""

    total: int
    """Cells in the grid (distinct keys)."""
    skipped: int
    """Cells already in the store."""
    ran: int = 0
    """Cells run and stored now."""
    failed: list[tuple[str, str]] = field(default_factory=list)
    """(cell label, traceback) of cells that raised; they are not stored."""
    run_id: str = ""
    """Identifier of this invocation, stored with each of its cells."""
    elsewhere: list[str] = field(default_factory=list)
    """Labels of cells another run on the same store ran or was running (claimed), so this one did not."""
    duplicates: int = 0
    """Cells of the grid given more than once (the same key), run once."""
    recovered: list[str] = field(default_factory=list)
    """Labels of cells whose result an earlier run kept beside the store (a full disk), stored now."""


def run_grid(
    cells: Sequence[Cell],
    store: ResultStore,
    *,
    workers: int = 1,
    executor: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
    task: Task = run_cell_safely,
) -> RunSummary:
    """Run the cells the store lacks, storing each as it finishes.

    Cells are claimed in the store one at a time, just before each starts: another
    run on the same store skips what this one holds and the other way round, so
    both finish the grid between them. A cell given twice (the same key) runs once.

    Args:
        cells: the grid.
        store: where results go; cells whose key it holds are skipped.
        workers: processes (local) or CPUs of a local Ray instance.
        executor: "local" (one process when workers is 1, else a process pool) or "ray".
        ray_address: cluster address for the Ray executor; None starts a local instance.
        progress: show a progress bar with cells done, the latest cell and an ETA.
        task: what runs each cell (tests replace it; module-level for the pool and Ray).

    Returns:
        A :class:`RunSummary`.
    """
    if store.readonly:
        raise StoreError(f"the results store {store.path!r} was opened read-only; cells cannot be stored")
    unique, keys = [], set()
    for cell in cells:  # the first of each key, in order
        if cell.key not in keys:
            keys.add(cell.key)
            unique.append(cell)
    done = store.done_keys()
    todo = [cell for cell in unique if cell.key not in done]
    summary = RunSummary(
        total=len(unique),
        skipped=len(unique) - len(todo),
        run_id=uuid.uuid4().hex,
        duplicates=len(cells) - len(unique),
    )
    todo = _store_unsaved(todo, store, summary)
    if executor == "ray":
        runner: SerialExecutor | ProcessExecutor | RayExecutor = RayExecutor(ray_address, workers, task)
    elif executor == "local":
        runner = SerialExecutor(task) if workers <= 1 else ProcessExecutor(workers, task)
    else:
        raise ValueError(f"executor must be 'local' or 'ray', got {executor!r}")
    bar = tqdm(
        total=len(unique), initial=summary.skipped, unit="cell", disable=not progress, dynamic_ncols=True
    )
    passed: list[Cell] = []

    def claimed(candidates: Iterable[Cell]) -> Iterator[Cell]:
        for cell in candidates:
            if _claim(store, cell, summary):
                yield cell
            else:
                passed.append(cell)

    def source() -> Iterator[Cell]:
        yield from claimed(todo)
        # Cells another run held when their turn came: run those it gave up (it failed or died).
        retry, passed[:] = list(passed), []
        yield from claimed(retry)

    def on_start(cell: Cell) -> None:
        bar.set_postfix_str(f"running {cell.label}")

    def on_finish(cell: Cell, outcome: Outcome) -> None:
        result, error = outcome
        if result is None:
            summary.failed.append((cell.label, error or "unknown error"))
            bar.write(f"cell {cell.label} failed:\n{error}")
            _release(store, cell.key, summary.run_id)
        else:
            try:
                _put(store, cell, result, summary.run_id)
                summary.ran += 1
            except (StoreFullError, OSError, sqlite3.OperationalError) as refused:
                if not is_full(refused):
                    raise
                raise _full_disk(store, cell, result, refused, summary) from refused
            except StoreError as refused:
                if cell.key in store.done_keys():  # another run stored it first: keep its row
                    summary.elsewhere.append(cell.label)
                else:
                    summary.failed.append((cell.label, str(refused)))
                    bar.write(f"cell {cell.label} failed: {refused}")
                _release(store, cell.key, summary.run_id)
        bar.update(1)
        bar.set_postfix_str(f"finished {cell.label}")

    try:
        if todo:
            with store.keep_alive(summary.run_id):
                runner.run(source(), on_start, on_finish)
    finally:
        bar.close()
        _release(store, None, summary.run_id)
    summary.elsewhere.extend(cell.label for cell in passed)
    return summary


def _claim(store: ResultStore, cell: Cell, summary: RunSummary) -> bool:
    """Claim a cell; a store that cannot be written (a full disk) stops the run before the cell trains."""
    try:
        return store.claim(cell.key, summary.run_id)
    except (OSError, sqlite3.OperationalError) as error:
        full = is_full(error)
        kind = StoreFullError if full else StoreError
        raise kind(
            f"the disk holding the results store {store.path!r} {'is full' if full else 'cannot be written'} "
            f"({error}): the run stopped before cell {cell.label}, with no trained cell lost ({summary.ran} "
            f"stored); {'free some space and ' if full else ''}run the same command again"
        ) from error


def _put(store: ResultStore, cell: Cell, result: CellResult, run_id: str) -> None:
    """Store a cell; on a full disk wait :data:`FULL_RETRY_SECONDS` and try once more."""
    try:
        store.put(cell, result, run_id=run_id)
    except (StoreFullError, OSError, sqlite3.OperationalError) as error:
        if not is_full(error):
            raise
        time.sleep(FULL_RETRY_SECONDS)
        store.put(cell, result, run_id=run_id)


def _full_disk(
    store: ResultStore, cell: Cell, result: CellResult, error: BaseException, summary: RunSummary
) -> StoreFullError:
    """The one error a run ends with on a full disk, once the trained result is kept beside the store."""
    try:
        kept = store.save_unsaved(cell, result)
        where = f"its result is kept in {kept!r}, and the next run on this store stores it without training"
    except (OSError, ValueError) as failed:
        where = f"its result could not be kept beside the store either ({failed}), so the cell will run again"
    cause = error.__cause__ if isinstance(error, StoreFullError) and error.__cause__ else error
    return StoreFullError(
        f"the disk holding the results store {store.path!r} is full ({cause}): cell {cell.label} "
        f"({cell.key[:12]}) trained but was not stored; {where}. {summary.ran} cells of this run were stored "
        "before it stopped and gave up its claims: free some space and run the same command again"
    )


def _release(store: ResultStore, key: str | None, run_id: str) -> None:
    """Give up one claim (or all of ``run_id``'s); on a full or broken disk the claims go stale instead, and
    another run takes them over once their heartbeat is old (:data:`fir_eval.store.STALE_SECONDS`)."""
    try:
        if key is None:
            store.release_all(run_id)
        else:
            store.release(key, run_id)
    except (OSError, StoreError, sqlite3.Error) as error:
        print(f"fir-eval: warning: could not release the claims of this run ({error})", file=sys.stderr)


def _store_unsaved(todo: list[Cell], store: ResultStore, summary: RunSummary) -> list[Cell]:
    """Store the results an earlier run kept beside the store (a full disk); the cells still to run."""
    rest = []
    for cell in todo:
        found = store.unsaved(cell.key)
        if found is None:
            rest.append(cell)
            continue
        path, result = found
        store.put(cell, result, run_id=summary.run_id)
        os.remove(path)
        summary.recovered.append(cell.label)
        summary.skipped += 1
    return rest
