"""Shared machinery of the benchmark suite (``make bench``).

Every figure is a ratio of two timings taken side by side: the two calls
alternate, round after round, and each side's median is taken, so that a noisy
machine slows both alike instead of deciding the answer. Each benchmark records
its ratio with :func:`record`; the terminal summary prints them all against
their targets. Targets are goals, reported, never asserted.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pytest
import torch

from fir_memory import FearMemory
from fir_memory.dataset import PhobiaDataset
from fir_memory.minigrid import codes
from fir_memory.minigrid.collection import collect_with_heldout

torch.set_num_threads(int(os.environ.get("FIR_BENCH_THREADS", "2")))


@dataclass
class Figure:
    section: str
    name: str
    value: float
    target: str
    met: bool | None
    note: str = ""


FIGURES: list[Figure] = []


def record(
    section: str, name: str, value: float, target: str = "", met: bool | None = None, note: str = ""
) -> None:
    """Keep a figure for the summary table."""
    FIGURES.append(Figure(section, name, value, target, met, note))


def paired_seconds(
    first: Callable[[], object], second: Callable[[], object], *, budget: float = 1.0, min_rounds: int = 5
) -> tuple[float, float]:
    """Median seconds of ``first`` and of ``second``, called alternately for about ``budget`` seconds."""
    first(), second()  # warm-up: caches, lazy initialisation, thread pools
    times: tuple[list[float], list[float]] = ([], [])
    deadline = time.perf_counter() + budget
    while len(times[0]) < min_rounds or time.perf_counter() < deadline:
        for fn, bucket in ((first, times[0]), (second, times[1])):
            start = time.perf_counter()
            fn()
            bucket.append(time.perf_counter() - start)
    return statistics.median(times[0]), statistics.median(times[1])


Trainer = Callable[[FearMemory | None], Iterator[tuple[int, float]]]
"""A training run in segments: with fear from the memory or plain (None), each ``next`` runs one
PPO update (rollout and epochs) and gives the steps so far and the seconds spent so far between
the fear wrappers' two clocks."""


def training_overhead(
    trainer: Trainer,
    memory: FearMemory,
    rounds: int,
    envs: int,
    *,
    segments: int,
    cache: bool = True,
) -> tuple[float, str]:
    """Steps per second of a training run with fear over a plain one, the two run in lock-step.

    Each round runs one training with fear and one plain, one update of one then one
    update of the other, ``segments`` updates each, so that a slow spell of the
    machine (on a shared machine whole seconds run 20% slower or faster) falls on
    both alike. A round's ratio is the two runs' steps per second; the figure is the
    median over rounds. Each round's run with fear starts from an empty fear cache, so
    that it pays for the views it has not seen yet, as a training run would.

    Args:
        trainer: makes a training run (see :data:`Trainer`).
        memory: the fitted memory.
        rounds: pairs of runs, after one plain warm-up update.
        envs: environments per vector step, to turn the share into microseconds per vector step.
        segments: updates per run.
        cache: whether the memory's fear cache is on (False: every view is scored).

    Returns:
        The median ratio and a note: speeds, the fear wrappers' share and time per vector step, and
        the cache's hit rate.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the harness runs each cell
    capacity = memory.fear_cache.capacity
    memory.fear_cache.capacity = capacity if cache else 0
    try:
        next(trainer(None))  # warm-up
        ratios, speeds, plain_speeds, shares, hit_rates = [], [], [], [], []
        for _ in range(rounds):
            memory.fear_cache.clear()
            memory.fear_cache.reset_counts()
            runs = (trainer(memory), trainer(None))
            seconds, steps, clocks = [0.0, 0.0], [0, 0], [0.0, 0.0]
            for _ in range(segments):
                for side, run in enumerate(runs):
                    start = time.perf_counter()
                    steps[side], clocks[side] = next(run)
                    seconds[side] += time.perf_counter() - start
            speed, plain = steps[0] / seconds[0], steps[1] / seconds[1]
            ratios.append(speed / plain)
            speeds.append(speed)
            plain_speeds.append(plain)
            shares.append(clocks[0] / seconds[0] - clocks[1] / seconds[1])  # less what the clocks cost
            hit_rates.append(memory.fear_cache.hit_rate)
    finally:
        torch.set_num_threads(threads)
        memory.fear_cache.capacity = capacity
    ratio = statistics.median(ratios)
    share = statistics.median(shares)
    speed = statistics.median(speeds)
    note = (
        f"median {speed:.0f} vs {statistics.median(plain_speeds):.0f} steps/s, rounds {min(ratios):.3f}-"
        f"{max(ratios):.3f}; {share:.1%} of the time in the fear wrappers, "
        f"{share * envs / speed * 1e6:.0f} us per vector step (1 - share = {1 - share:.3f})"
    )
    if cache:
        note += f"; {statistics.median(hit_rates):.1%} of views from the fear cache"
    return ratio, note


def synthetic_views(n: int, seed: int = 0) -> PhobiaDataset:
    """``n`` MiniGrid-like views, fast: phobia views with a few cells redrawn, labelled by the oracle."""
    base, _ = collect_with_heldout(64, heldout_per_class=1, seed=seed)
    rng = np.random.default_rng(seed)
    views = base.obs[rng.integers(0, len(base), n)].copy()
    cells = rng.integers(0, codes.VIEW_SIZE, size=(n, 6, 2))
    objects = rng.choice([1, 2, codes.BALL, 8, codes.LAVA], size=(n, 6))
    rows = np.repeat(np.arange(n), 6)
    views[rows, cells[..., 0].ravel(), cells[..., 1].ravel(), 0] = objects.ravel()
    return PhobiaDataset(views, codes.oracle_labels(views), {"source": "synthetic", "seed": seed})


@pytest.fixture(scope="session")
def phobia_pair():
    return collect_with_heldout(64, seed=0)


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if not FIGURES:
        return
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    write = terminalreporter.write_line
    write("")
    threads = torch.get_num_threads()
    write(f"fir-memory benchmark ratios ({cores} cores, torch {torch.__version__}, {threads} threads)")
    section = None
    for figure in FIGURES:
        if figure.section != section:
            section = figure.section
            write("")
            write(f"== {section}")
        verdict = {True: "met", False: "MISSED", None: ""}[figure.met]
        line = f"  {figure.name:<46} {figure.value:>9.3f}  {figure.target:<10} {verdict:<6} {figure.note}"
        write(line.rstrip())
