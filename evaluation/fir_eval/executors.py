"""Running the cells of a grid: in this process, in a local process pool, or on Ray.

Every executor hands each finished cell back to the driver process, which alone
writes the store, so all three give the same rows for the same cells.
"""

from __future__ import annotations

import multiprocessing
import traceback
import uuid
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field

from tqdm.auto import tqdm

from fir_eval.cell import CellResult, run_cell
from fir_eval.grid import Cell
from fir_eval.store import ResultStore

Outcome = tuple[CellResult | None, str | None]
"""A cell's result, or None and the error's traceback."""
OnFinish = Callable[[Cell, Outcome], None]


def run_cell_safely(cell: Cell) -> Outcome:
    """Run a cell and turn any exception into its traceback text (picklable across processes)."""
    try:
        return run_cell(cell), None
    except Exception:  # a failing cell must not stop the others
        return None, traceback.format_exc()


class _Starts:
    """Reports cells as started in submission order, as many at once as there are workers.

    Pools take queued cells in order, so this tells the progress bar which cell a
    freed worker picks up without asking the worker.
    """

    def __init__(self, cells: Sequence[Cell], workers: int, on_start: Callable[[Cell], None]) -> None:
        self._cells, self._on_start, self._index = cells, on_start, 0
        for _ in range(min(workers, len(cells))):
            self.next()

    def next(self) -> None:
        if self._index < len(self._cells):
            self._on_start(self._cells[self._index])
            self._index += 1


class SerialExecutor:
    """Runs cells one after another in this process."""

    def run(self, cells: Sequence[Cell], on_start: Callable[[Cell], None], on_finish: OnFinish) -> None:
        for cell in cells:
            on_start(cell)
            on_finish(cell, run_cell_safely(cell))


class ProcessExecutor:
    """Runs cells in a pool of ``workers`` fresh (spawned) processes on this machine."""

    def __init__(self, workers: int) -> None:
        self.workers = workers

    def run(self, cells: Sequence[Cell], on_start: Callable[[Cell], None], on_finish: OnFinish) -> None:
        context = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=context)
        try:
            pending = {pool.submit(run_cell_safely, cell): cell for cell in cells}
            starts = _Starts(cells, self.workers, on_start)
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    cell = pending.pop(future)
                    try:
                        outcome = future.result()
                    except Exception:  # the worker process itself died
                        outcome = (None, traceback.format_exc())
                    on_finish(cell, outcome)
                    starts.next()
        finally:
            pool.shutdown(wait=False, cancel_futures=True)


class RayExecutor:
    """Runs cells as Ray tasks, one CPU each.

    Args:
        address: a running cluster's address (e.g. ``ray://host:10001`` or ``auto``);
            None starts a local instance with ``workers`` CPUs.
        workers: CPUs of a local instance.
    """

    def __init__(self, address: str | None, workers: int) -> None:
        self.address = address
        self.workers = workers

    def run(self, cells: Sequence[Cell], on_start: Callable[[Cell], None], on_finish: OnFinish) -> None:
        try:
            import ray
        except ImportError as error:
            raise ImportError("the Ray executor needs Ray: pip install 'fir-memory-eval[ray]'") from error
        started_here = not ray.is_initialized()
        if started_here:
            options = {"include_dashboard": False, "log_to_driver": False}
            if self.address is None:
                options["num_cpus"] = self.workers
            ray.init(address=self.address, **options)
        try:
            task = ray.remote(num_cpus=1)(run_cell_safely)
            pending = {task.remote(cell): cell for cell in cells}
            starts = _Starts(cells, self.workers, on_start)
            while pending:
                finished, _ = ray.wait(list(pending), num_returns=1)
                cell = pending.pop(finished[0])
                try:
                    outcome = ray.get(finished[0])
                except Exception:
                    outcome = (None, traceback.format_exc())
                on_finish(cell, outcome)
                starts.next()
        finally:
            if started_here:
                ray.shutdown()


@dataclass
class RunSummary:
    """What :func:`run_grid` did."""

    total: int
    """Cells in the grid."""
    skipped: int
    """Cells already in the store."""
    ran: int = 0
    """Cells run and stored now."""
    failed: list[tuple[str, str]] = field(default_factory=list)
    """(cell label, traceback) of cells that raised; they are not stored."""
    run_id: str = ""
    """Identifier of this invocation, stored with each of its cells."""


def run_grid(
    cells: Sequence[Cell],
    store: ResultStore,
    *,
    workers: int = 1,
    executor: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
) -> RunSummary:
    """Run the cells the store lacks, storing each as it finishes.

    Args:
        cells: the grid.
        store: where results go; cells whose key it holds are skipped.
        workers: processes (local) or CPUs of a local Ray instance.
        executor: "local" (one process when workers is 1, else a process pool) or "ray".
        ray_address: cluster address for the Ray executor; None starts a local instance.
        progress: show a progress bar with cells done, the latest cell and an ETA.

    Returns:
        A :class:`RunSummary`.
    """
    done = store.done_keys()
    todo = [cell for cell in cells if cell.key not in done]
    summary = RunSummary(total=len(cells), skipped=len(cells) - len(todo), run_id=uuid.uuid4().hex)
    if executor == "ray":
        runner: SerialExecutor | ProcessExecutor | RayExecutor = RayExecutor(ray_address, workers)
    elif executor == "local":
        runner = SerialExecutor() if workers <= 1 else ProcessExecutor(workers)
    else:
        raise ValueError(f"executor must be 'local' or 'ray', got {executor!r}")
    bar = tqdm(
        total=len(cells), initial=summary.skipped, unit="cell", disable=not progress, dynamic_ncols=True
    )

    def on_start(cell: Cell) -> None:
        bar.set_postfix_str(f"running {cell.label}")

    def on_finish(cell: Cell, outcome: Outcome) -> None:
        result, error = outcome
        if result is None:
            summary.failed.append((cell.label, error or "unknown error"))
            bar.write(f"cell {cell.label} failed:\n{error}")
        else:
            store.put(cell, result, run_id=summary.run_id)
            summary.ran += 1
        bar.update(1)
        bar.set_postfix_str(f"finished {cell.label}")

    try:
        if todo:
            runner.run(todo, on_start, on_finish)
    finally:
        bar.close()
    return summary
