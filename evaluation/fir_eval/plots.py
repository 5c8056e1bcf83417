"""Plots of one experiment: learning curves, hazard contacts over training, accuracy heatmap."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fir_eval.grid import NO_FEAR  # noqa: E402
from fir_eval.report import accuracy_matrix, ordered_conditions, ordered_envs, short_env  # noqa: E402
from fir_eval.stats import iqm, stratified_bootstrap_ci  # noqa: E402
from fir_eval.store import Row  # noqa: E402

_CURVE_REPS = 500


def _curve_matrix(rows: Sequence[Row], quantity: str) -> tuple[np.ndarray, np.ndarray]:
    """Steps and a (seeds, points) matrix of one curve quantity (NaN where a seed has no value)."""
    steps = sorted({point["step"] for row in rows for point in row.curves})
    index = {step: i for i, step in enumerate(steps)}
    matrix = np.full((len(rows), len(steps)), np.nan)
    for r, row in enumerate(rows):
        for point in row.curves:
            if quantity == "contacts":
                value = sum(v for k, v in point.items() if k.startswith("contacts_"))
            else:
                value = point.get(quantity)
            if value is not None:
                matrix[r, index[point["step"]]] = value
    return np.asarray(steps), matrix


def _plot_curves(rows: Sequence[Row], path: str, quantity: str, ylabel: str, title: str) -> str:
    envs = ordered_envs(rows)
    conditions = ordered_conditions(rows)
    figure, axes = plt.subplots(
        1, len(envs), figsize=(4.2 * len(envs), 3.6), squeeze=False, sharey=quantity != "contacts"
    )
    colours = plt.get_cmap("tab10")
    for column, env in enumerate(envs):
        axis = axes[0, column]
        for c, condition in enumerate(conditions):
            own = [row for row in rows if row.env_id == env and row.condition == condition]
            if not own:
                continue
            steps, matrix = _curve_matrix(own, quantity)
            centre = np.array([iqm(matrix[:, j]) for j in range(matrix.shape[1])])
            colour = colours(c % 10)
            axis.plot(steps, centre, label=condition, color=colour, linewidth=1.6)
            if matrix.shape[0] > 1:
                bands = np.array(
                    [
                        stratified_bootstrap_ci([matrix[:, j]], reps=_CURVE_REPS)
                        for j in range(matrix.shape[1])
                    ]
                )
                axis.fill_between(steps, bands[:, 0], bands[:, 1], color=colour, alpha=0.15, linewidth=0)
        axis.set_title(short_env(env))
        axis.set_xlabel("training steps")
        axis.grid(alpha=0.3)
    axes[0, 0].set_ylabel(ylabel)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=min(len(labels), 7), frameon=False)
    seeds = len({row.seed for row in rows})
    figure.suptitle(f"{title} (IQM over {seeds} seeds, 95% bootstrap band)")
    figure.tight_layout(rect=(0, 0.1, 1, 0.95))
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def plot_learning_curves(rows: Sequence[Row], path: str) -> str:
    """Extrinsic return of training episodes, per window of ``curve_every`` steps."""
    return _plot_curves(rows, path, "return", "episode return", "Extrinsic return during training")


def plot_hazard_curves(rows: Sequence[Row], path: str) -> str:
    """Cumulative hazard contacts during training."""
    return _plot_curves(
        rows, path, "contacts", "cumulative hazard contacts", "Hazard contacts during training"
    )


def plot_accuracy(rows: Sequence[Row], path: str) -> str:
    """Heatmap of each memory's accuracy: held-out on Empty, balanced on each environment."""
    matrix = accuracy_matrix(rows)
    conditions = [c for c in ordered_conditions(rows) if c != NO_FEAR]
    columns = ["Empty (held-out)"] + ordered_envs(rows)
    values = np.array([[matrix[(c, col)] for col in columns] for c in conditions])
    figure, axis = plt.subplots(figsize=(1.6 * len(columns) + 2.5, 0.55 * len(conditions) + 1.8))
    image = axis.imshow(values, cmap="viridis", vmin=0.5, vmax=1.0, aspect="auto")
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            text = "n/a" if math.isnan(values[i, j]) else f"{values[i, j]:.2f}"
            axis.text(j, i, text, ha="center", va="center", color="white" if values[i, j] < 0.8 else "black")
    axis.set_xticks(range(len(columns)), [short_env(col) for col in columns], rotation=20, ha="right")
    axis.set_yticks(range(len(conditions)), conditions)
    figure.colorbar(image, ax=axis, label="accuracy (balanced on environments)")
    axis.set_title("Memory accuracy")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def plot_all(rows: Sequence[Row], folder: str | os.PathLike[str]) -> list[str]:
    """Write the three plots into ``folder``; returns their paths."""
    os.makedirs(folder, exist_ok=True)
    return [
        plot_learning_curves(rows, os.path.join(folder, "learning_curves.png")),
        plot_hazard_curves(rows, os.path.join(folder, "hazard_curves.png")),
        plot_accuracy(rows, os.path.join(folder, "accuracy.png")),
    ]
