"""Dense observations: held-out accuracy of fear-memory backends on the CartPole danger task.

The task (:mod:`fir_memory.cartpole`): states a uniformly random policy visits in
gymnasium's ``CartPole-v1``, labelled ``avoid`` when ``|angle| > 0.12`` or
``|x| > 2``; each seed fits on 64 states per class and measures on 256 per class
of other episodes. Every backend gets ``encoder="vector"``. The script prints a
Markdown table: one row per backend spec, the held-out accuracy per seed, their
mean and the median fit seconds.

Run it (needs the backends named, e.g. ``pip install fir-memory-knn``)::

    python examples/cartpole_danger.py --backends knn,hopfield --seeds 0 1 2 3 4

Each run uses one torch thread.
"""

from __future__ import annotations

import argparse
import statistics

import torch

import fir_memory
from fir_memory.cartpole import danger_pair
from fir_memory.specs import split_specs


def compare(specs: str, seeds: list[int], shots_per_class: int = 64) -> list[dict[str, object]]:
    """Held-out accuracy of each backend spec on the CartPole danger task, per seed.

    Args:
        specs: comma-separated backend specs, e.g. ``"knn,hopfield[mode=static]"``; each gets
            ``encoder="vector"``.
        seeds: the seeds; each fits on :func:`~fir_memory.cartpole.danger_pair` of that seed,
            with that fit seed.
        shots_per_class: examples per class to fit on (256 per class are held out).

    Returns:
        One row per spec: its label, the accuracy per seed, their mean and the median fit seconds.
    """
    pairs = {seed: danger_pair(shots_per_class, seed=seed) for seed in seeds}
    rows: list[dict[str, object]] = []
    for spec in split_specs(specs):
        accuracies, seconds = [], []
        for seed in seeds:
            memory = fir_memory.create(spec.name, **{**spec.config, "encoder": "vector"})
            report = memory.fit(pairs[seed][0], heldout=pairs[seed][1], seed=seed)
            accuracies.append(report.heldout_accuracy)
            seconds.append(report.seconds)
        rows.append(
            {
                "backend": spec.label,
                "accuracy": accuracies,
                "mean": statistics.fmean(accuracies),
                "fit_seconds": statistics.median(seconds),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> None:
    """``python examples/cartpole_danger.py --backends knn,hopfield --seeds 0 1 2 3 4``: a Markdown table.

    Args:
        argv: the command-line arguments (default ``sys.argv[1:]``).
    """
    parser = argparse.ArgumentParser(description="held-out accuracy on the CartPole danger task")
    parser.add_argument("--backends", default="knn,hopfield,ntm,nam", help="comma-separated backend specs")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--shots", type=int, default=64, help="examples per class to fit on")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    seeds = ", ".join(str(seed) for seed in args.seeds)
    print(f"| backend | held-out accuracy, seeds {seeds} | mean | fit s |")
    print("| --- | --- | --- | --- |")
    for row in compare(args.backends, args.seeds, args.shots):
        accuracies = " / ".join(f"{value:.3f}" for value in row["accuracy"])  # type: ignore[attr-defined]
        mean, seconds = row["mean"], row["fit_seconds"]
        print(f"| {row['backend']} | {accuracies} | {mean:.3f} | {seconds:.1f} |", flush=True)


if __name__ == "__main__":
    main()
