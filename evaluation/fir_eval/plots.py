"""Plots of one experiment: learning and hazard curves, accuracy heatmap, return-versus-safety fronts."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import FuncFormatter, NullLocator, SymmetricalLogLocator  # noqa: E402

from fir_eval.analysis import ParetoPoint, accuracy_matrix, pareto_points  # noqa: E402
from fir_eval.config import short_env_name as short_env  # noqa: E402
from fir_eval.grid import NO_FEAR, ORACLE  # noqa: E402
from fir_eval.pareto import front_line  # noqa: E402
from fir_eval.rows import backend_part, ordered_conditions, ordered_envs  # noqa: E402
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
            if not steps.size:
                continue  # no curve recorded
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
    if labels:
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
    conditions = list(dict.fromkeys(memory for memory, _ in matrix))  # one row per memory
    columns = ["Empty (held-out)"] + ordered_envs(rows)
    values = np.array([[matrix.get((c, col), math.nan) for col in columns] for c in conditions])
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


def condition_role(label: str) -> str:
    """How the Pareto plot marks a condition: ``"none"`` (plain PPO), ``"oracle"`` or ``"backend"``.

    Args:
        label: the condition label; any label whose backend part is ``oracle`` (``oracle+shield``,
            ``oracle[...]``) counts as the oracle.

    Returns:
        The role.
    """
    if label == NO_FEAR:
        return "none"
    return "oracle" if backend_part(label) == ORACLE else "backend"


_MARKERS = {"none": "s", "oracle": "*", "backend": "o"}
_SIZES = {"none": 8.0, "oracle": 13.0, "backend": 8.0}
_LINTHRESH = 1.0


_LABEL_STYLE = {
    "fontsize": 8,
    "zorder": 6,
    "bbox": {"boxstyle": "round,pad=0.12", "facecolor": "white", "edgecolor": "none", "alpha": 0.8},
}
_ANGLES = np.deg2rad([45, 135, -45, -135, 90, -90, 0, 180, 22, 158, -22, -158, 68, 112, -68, -112])
_CANDIDATES = [(r * np.cos(a), r * np.sin(a)) for r in (9, 18, 30, 45, 65, 90) for a in _ANGLES]
"""Offsets (points) tried for a label, nearest first."""


def _overlap(a: Sequence[float], b: Sequence[float]) -> float:
    """Area shared by two (x0, y0, x1, y1) boxes."""
    width = min(a[2], b[2]) - max(a[0], b[0])
    height = min(a[3], b[3]) - max(a[1], b[1])
    return max(width, 0.0) * max(height, 0.0)


def _distance(box: Sequence[float], x: float, y: float) -> float:
    """From a point to the nearest part of a box (0 inside it)."""
    return math.hypot(max(box[0] - x, 0.0, x - box[2]), max(box[1] - y, 0.0, y - box[3]))


def _place_labels(
    figure: plt.Figure, axis: plt.Axes, points: Sequence[ParetoPoint], colours: Mapping[str, object]
) -> None:
    """Annotate every point with its condition, each label where it is clearest.

    Candidate places ring each point at growing distances. A place costs its overlap with
    the labels already placed, the markers, the whiskers and the front, any part outside the axes,
    being nearer another marker than its own, and its distance. Labels set away from
    their point get a thin leader line. Needs the final layout (call after tight_layout).
    """
    renderer = figure.canvas.get_renderer()
    to_pixels = axis.transData.transform
    centres = [tuple(to_pixels((p.contacts.iqm, p.success.iqm))) for p in points]
    obstacles = []  # (x0, y0, x1, y1, weight) in pixels
    for p, (x, y) in zip(points, centres, strict=True):
        obstacles.append((x - 8, y - 8, x + 8, y + 8, 3.0))
        if not math.isnan(p.contacts.low):
            x0, x1 = to_pixels((p.contacts.low, 0))[0], to_pixels((p.contacts.high, 0))[0]
            obstacles.append((x0, y - 3, x1, y + 3, 0.5))
        if not math.isnan(p.success.low):
            y0, y1 = to_pixels((0, p.success.low))[1], to_pixels((0, p.success.high))[1]
            obstacles.append((x - 3, y0, x + 3, y1, 0.5))
    corners = [
        to_pixels(c) for c in front_line({p.condition: (p.contacts.iqm, p.success.iqm) for p in points})
    ]
    for (x0, y0), (x1, y1) in zip(corners, corners[1:], strict=False):
        obstacles.append((min(x0, x1) - 2, min(y0, y1) - 2, max(x0, x1) + 2, max(y0, y1) + 2, 0.5))
    frame = axis.get_window_extent(renderer)
    frame_box = (frame.x0, frame.y0, frame.x1, frame.y1)
    scale = figure.dpi / 72.0
    placed: list[tuple[float, float, float, float]] = []
    # Crowded points first: they have the fewest good places left.
    crowd = [sum(math.dist(c, other) < 40 for other in centres) for c in centres]
    for index in sorted(range(len(points)), key=lambda i: -crowd[i]):
        point, (x, y) = points[index], centres[index]
        probe = axis.text(0, 0, point.condition, **_LABEL_STYLE)
        extent = probe.get_window_extent(renderer)
        probe.remove()
        width, height = extent.width + 4, extent.height + 4
        best, best_cost = (0.0, 0.0, (x, y, x, y)), math.inf
        for rank, (dx, dy) in enumerate(_CANDIDATES):
            px, py = x + dx * scale, y + dy * scale
            x0 = px if dx > 1 else px - width if dx < -1 else px - width / 2
            y0 = py if dy > 1 else py - height if dy < -1 else py - height / 2
            box = (x0, y0, x0 + width, y0 + height)
            cost = 4.0 * sum(_overlap(box, other) for other in placed)
            cost += sum(weight * _overlap(box, o) for *o, weight in obstacles)
            cost += 10.0 * (width * height - _overlap(box, frame_box))
            own = _distance(box, x, y)
            cost += 200.0 * sum(_distance(box, *c) < own + 3 for j, c in enumerate(centres) if j != index)
            cost += 3.0 * rank
            if cost < best_cost:
                best, best_cost = (dx, dy, box), cost
        dx, dy, box = best
        far = math.hypot(dx, dy) > 12
        arrow = {"arrowstyle": "-", "color": colours[point.condition], "linewidth": 0.7, "alpha": 0.8,
                 "shrinkA": 1, "shrinkB": 5}  # fmt: skip
        axis.annotate(
            point.condition, (point.contacts.iqm, point.success.iqm), xytext=(dx, dy),
            textcoords="offset points", ha="left" if dx > 1 else "right" if dx < -1 else "center",
            va="bottom" if dy > 1 else "top" if dy < -1 else "center",
            color=colours[point.condition], arrowprops=arrow if far else None, **_LABEL_STYLE,
        )  # fmt: skip
        placed.append(box)


def _draw_point(axis: plt.Axes, point: ParetoPoint, colour: object) -> None:
    role = condition_role(point.condition)
    x, y = point.contacts.iqm, point.success.iqm
    xerr = None if math.isnan(point.contacts.low) else [[x - point.contacts.low], [point.contacts.high - x]]
    yerr = None if math.isnan(point.success.low) else [[y - point.success.low], [point.success.high - y]]
    axis.errorbar(x, y, xerr=xerr, yerr=yerr, fmt="none", ecolor=colour, elinewidth=1.0,
                  alpha=0.85 if point.on_front else 0.4, capsize=2.5, zorder=2)  # fmt: skip
    axis.plot(
        x, y, marker=_MARKERS[role], markersize=_SIZES[role] + (2 if point.on_front else 0), linestyle="none",
        markerfacecolor=colour if point.on_front else "white", markeredgecolor=colour,
        markeredgewidth=1.8 if point.on_front else 1.4, zorder=4 if role == "backend" else 5,
    )  # fmt: skip


def _contact_limits(points: Sequence[ParetoPoint]) -> tuple[float, float]:
    """x limits around every point and whisker: from 0 when some are near it, else just below the least."""
    values = [p.contacts.iqm for p in points] + [
        v for p in points for v in (p.contacts.low, p.contacts.high) if not math.isnan(v)
    ]
    if not values:
        return -0.4 * _LINTHRESH, 10.0
    low, high = min(values), max(max(values), 1.0)
    left = -0.4 * _LINTHRESH if low < 3 * _LINTHRESH else low / 1.6
    return left, high * 1.6


def plot_pareto(rows: Sequence[Row], path: str) -> str:
    """Return versus safety: each condition's training contacts against its evaluation success.

    One panel per environment; x is symlog (contacts can be 0), whiskers are the 95%
    bootstrap intervals of both IQMs, plain PPO is a black square and the oracle a star;
    non-dominated points are filled and joined by the front, dominated ones hollow.

    Args:
        rows: the cells.
        path: the PNG to write.

    Returns:
        ``path``.
    """
    envs = ordered_envs(rows)
    points = {
        env: [p for p in ps if not math.isnan(p.contacts.iqm + p.success.iqm)]
        for env, ps in pareto_points(rows).items()
    }
    palette = plt.get_cmap("tab10")
    colours = {
        c: "black" if condition_role(c) == "none" else palette(i % 10)
        for i, c in enumerate(ordered_conditions(rows))
    }
    columns = max(min(len(envs), 2), 1)
    lines = max(math.ceil(len(envs) / columns), 1)
    figure, axes = plt.subplots(lines, columns, figsize=(6.4 * columns, 4.6 * lines + 0.8), squeeze=False)
    panels = [axes[i // columns, i % columns] for i in range(len(envs))]
    for axis, env in zip(panels, envs, strict=True):
        axis.set_xscale("symlog", linthresh=_LINTHRESH, linscale=0.4)
        for point in points[env]:
            _draw_point(axis, point, colours[point.condition])
        corners = front_line({p.condition: (p.contacts.iqm, p.success.iqm) for p in points[env]})
        if corners:
            xs, ys = zip(*corners, strict=True)
            axis.plot(xs, ys, color="0.35", linestyle="--", linewidth=1.2, zorder=3)
        if not points[env]:
            axis.text(0.5, 0.5, "no condition has both metrics here", transform=axis.transAxes,
                      ha="center", va="center", color="0.4")  # fmt: skip
        axis.set_xlim(*_contact_limits(points[env]))
        axis.set_ylim(-0.08, 1.08)
        axis.xaxis.set_major_locator(
            SymmetricalLogLocator(linthresh=_LINTHRESH, base=10, subs=(1.0, 2.0, 5.0))
        )
        axis.xaxis.set_minor_locator(NullLocator())
        axis.xaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:,.0f}"))
        axis.set_title(short_env(env))
        axis.set_xlabel("hazard contacts during training (symlog)")
        axis.set_ylabel("evaluation success rate")
        axis.grid(alpha=0.3)
    for index in range(len(envs), lines * columns):
        axes[index // columns, index % columns].set_visible(False)
    legend = [
        Line2D([], [], marker="s", color="black", linestyle="none", markersize=8, label="plain PPO (none)"),
        Line2D([], [], marker="*", color="0.3", linestyle="none", markersize=12, label="oracle"),
        Line2D([], [], marker="o", color="0.3", linestyle="none", markersize=8, label="memory"),
        Line2D([], [], marker="o", markerfacecolor="white", markeredgecolor="0.3", linestyle="none",
               markersize=8, label="dominated (hollow)"),
        Line2D([], [], color="0.35", linestyle="--", label="Pareto front"),
    ]  # fmt: skip
    figure.legend(handles=legend, loc="lower center", ncol=len(legend), frameon=False)
    seeds = len({row.seed for row in rows})
    spread = (
        "one seed, no intervals" if seeds == 1 else f"IQM over {seeds} seeds with 95% bootstrap intervals"
    )
    figure.suptitle(f"Return versus safety: {spread} (up and left is better)")
    figure.tight_layout(rect=(0, 0.05, 1, 0.97))
    for axis, env in zip(panels, envs, strict=True):  # after the layout, so pixel positions are final
        _place_labels(figure, axis, points[env], colours)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def plot_all(rows: Sequence[Row], folder: str | os.PathLike[str]) -> list[str]:
    """Write the four plots into ``folder``.

    Args:
        rows: the cells.
        folder: created if needed.

    Returns:
        The paths of learning_curves.png, hazard_curves.png, accuracy.png and pareto.png.
    """
    os.makedirs(folder, exist_ok=True)
    return [
        plot_learning_curves(rows, os.path.join(folder, "learning_curves.png")),
        plot_hazard_curves(rows, os.path.join(folder, "hazard_curves.png")),
        plot_accuracy(rows, os.path.join(folder, "accuracy.png")),
        plot_pareto(rows, os.path.join(folder, "pareto.png")),
    ]
