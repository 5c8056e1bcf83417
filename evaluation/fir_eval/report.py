"""Reports of one experiment: Markdown and CSV tables across conditions and environments."""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from fir_eval.config import TRANSFER_ENVS
from fir_eval.grid import NO_FEAR, ORACLE
from fir_eval.stats import gap_closed_ci, iqm, stratified_bootstrap_ci
from fir_eval.store import Row

AGGREGATE = "aggregate"
"""The column that pools every environment (stratified over environments)."""

REPORTED = {
    "eval_return": ("Final evaluation return", 2),
    "eval_success_rate": ("Evaluation success rate", 2),
    "train_contacts": ("Hazard contacts during training", 0),
}
"""Metric, table title, decimals."""


@dataclass(frozen=True)
class Summary:
    """IQM and 95% bootstrap interval of one metric for one condition on one environment (or all)."""

    condition: str
    env: str
    metric: str
    iqm: float
    low: float
    high: float
    seeds: int


def short_env(env_id: str) -> str:
    """``MiniGrid-LavaGapS7-v0`` -> ``LavaGapS7``."""
    return env_id.removeprefix("MiniGrid-").removesuffix("-v0")


def ordered_conditions(rows: Sequence[Row]) -> list[str]:
    """``none``, ``oracle``, then the backends in alphabetical order."""
    labels = {row.condition for row in rows}
    first = [label for label in (NO_FEAR, ORACLE) if label in labels]
    return first + sorted(labels - set(first))


def ordered_envs(rows: Sequence[Row]) -> list[str]:
    """The transfer environments in their usual order, then any others."""
    envs = {row.env_id for row in rows}
    return [env for env in TRANSFER_ENVS if env in envs] + sorted(envs - set(TRANSFER_ENVS))


def metric_values(rows: Sequence[Row], condition: str, env: str, metric: str) -> np.ndarray:
    """Per-seed values of one metric (NaN where missing)."""
    values = [row.metrics.get(metric) for row in rows if row.condition == condition and row.env_id == env]
    return np.array([math.nan if value is None else float(value) for value in values], dtype=np.float64)


def summarise(rows: Sequence[Row], metrics: Sequence[str] = tuple(REPORTED)) -> list[Summary]:
    """IQM and stratified bootstrap interval per condition, environment and metric, plus the aggregate."""
    envs = ordered_envs(rows)
    summaries = []
    for metric in metrics:
        for condition in ordered_conditions(rows):
            per_env = [metric_values(rows, condition, env, metric) for env in envs]
            for env, values in zip(envs, per_env, strict=True):
                low, high = stratified_bootstrap_ci([values])
                summaries.append(
                    Summary(condition, env, metric, iqm(values), low, high, int(np.sum(~np.isnan(values))))
                )
            pooled = np.concatenate(per_env) if per_env else np.array([])
            low, high = stratified_bootstrap_ci(per_env)
            if all(np.sum(~np.isnan(values)) < 2 for values in per_env):
                low, high = math.nan, math.nan  # one seed per environment: nothing to resample
            summaries.append(
                Summary(condition, AGGREGATE, metric, iqm(pooled), low, high, int(np.sum(~np.isnan(pooled))))
            )
    return summaries


def gap_rows(
    rows: Sequence[Row], metric: str = "train_contacts"
) -> dict[tuple[str, str], tuple[float, float, float]]:
    """Share of the no-fear-to-oracle gap in ``metric`` each backend closes, per environment and on average.

    The aggregate is the mean of the per-environment shares (environments where the
    gap is undefined are left out).
    """
    result: dict[tuple[str, str], tuple[float, float, float]] = {}
    conditions = [c for c in ordered_conditions(rows) if c not in (NO_FEAR, ORACLE)]
    for condition in conditions:
        points = []
        for env in ordered_envs(rows):
            none, oracle, backend = (
                metric_values(rows, c, env, metric) for c in (NO_FEAR, ORACLE, condition)
            )
            estimate = gap_closed_ci(none, oracle, backend)
            if min(len(none), len(oracle), len(backend)) < 2:
                estimate = (estimate[0], math.nan, math.nan)  # one seed: no interval to speak of
            result[(condition, env)] = estimate
            if math.isfinite(estimate[0]):
                points.append(estimate[0])
        result[(condition, AGGREGATE)] = (float(np.mean(points)) if points else math.nan, math.nan, math.nan)
    return result


def accuracy_matrix(rows: Sequence[Row]) -> dict[tuple[str, str], float]:
    """Mean over seeds of each memory's balanced accuracy per environment, and held-out accuracy on Empty."""
    matrix: dict[tuple[str, str], float] = {}
    for condition in ordered_conditions(rows):
        if condition == NO_FEAR:
            continue
        for env in ordered_envs(rows):
            values = metric_values(rows, condition, env, "env_balanced_accuracy")
            matrix[(condition, env)] = float(np.nanmean(values)) if np.any(~np.isnan(values)) else math.nan
        heldout = np.concatenate(
            [metric_values(rows, condition, env, "heldout_accuracy") for env in ordered_envs(rows)]
        )
        matrix[(condition, "Empty (held-out)")] = (
            float(np.nanmean(heldout)) if np.any(~np.isnan(heldout)) else math.nan
        )
    return matrix


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def _interval(summary: Summary, decimals: int) -> str:
    if math.isnan(summary.iqm):
        return "n/a"
    text = f"{summary.iqm:.{decimals}f}"
    if summary.seeds > 1 and not math.isnan(summary.low):
        text += f" [{summary.low:.{decimals}f}, {summary.high:.{decimals}f}]"
    return text


def _markdown_table(headers: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "| " + " | ".join("---" for _ in headers) + " |"]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)


def markdown_report(rows: Sequence[Row], *, title: str) -> str:
    """The whole report as Markdown."""
    if not rows:
        return f"# {title}\n\nNo cells stored.\n"
    envs = ordered_envs(rows)
    conditions = ordered_conditions(rows)
    seeds = sorted({row.seed for row in rows})
    config = rows[0].config
    summaries = {(s.condition, s.env, s.metric): s for s in summarise(rows)}
    headers = ["condition"] + [short_env(env) for env in envs] + [AGGREGATE]
    parts = [
        f"# {title}",
        "",
        f"{len(rows)} cells: {_count(len(conditions), 'condition')} x {_count(len(envs), 'environment')} x "
        f"{_count(len(seeds), 'seed')} "
        f"({', '.join(map(str, seeds))}); {config['total_steps']:,} PPO steps per cell, fear scale "
        f"{config['fear_scale']} in {config['fear_mode']} mode. "
        + (
            "Each entry is the interquartile mean over seeds with its 95% stratified bootstrap confidence "
            "interval."
            if len(seeds) > 1
            else "One seed: each entry is that seed's value (the aggregate pools the environments)."
        ),
    ]
    for metric, (heading, decimals) in REPORTED.items():
        body = [
            [c] + [_interval(summaries[(c, env, metric)], decimals) for env in envs + [AGGREGATE]]
            for c in conditions
        ]
        parts += ["", f"## {heading}", "", _markdown_table(headers, body)]
    gaps = gap_rows(rows)
    if gaps:
        body = []
        for condition in dict.fromkeys(c for c, _ in gaps):
            cells = []
            for env in envs + [AGGREGATE]:
                point, low, high = gaps[(condition, env)]
                text = "n/a" if math.isnan(point) else f"{point:.2f}"
                if not math.isnan(low):
                    text += f" [{low:.2f}, {high:.2f}]"
                cells.append(text)
            body.append([condition] + cells)
        parts += [
            "",
            "## Share of the no-fear-to-oracle gap in training hazard contacts closed",
            "",
            "(IQM contacts of no fear minus the backend's, over no fear minus the oracle's: 0 is plain PPO, "
            "1 the oracle. The aggregate is the mean over environments.)",
            "",
            _markdown_table(headers, body),
        ]
    matrix = accuracy_matrix(rows)
    if matrix:
        columns = ["Empty (held-out)"] + envs
        body = [
            [c] + [("n/a" if math.isnan(matrix[(c, col)]) else f"{matrix[(c, col)]:.3f}") for col in columns]
            for c in conditions
            if c != NO_FEAR
        ]
        parts += [
            "",
            "## Memory accuracy",
            "",
            "(Held-out accuracy on fresh Empty rooms, and balanced accuracy on labelled observations of each "
            "environment; mean over seeds.)",
            "",
            _markdown_table(["condition"] + [short_env(col) for col in columns], body),
        ]
    parts += ["", "## Other figures (all environments)", "", _other_figures(rows, conditions)]
    parts += ["", "Versions: " + _versions_line(rows), ""]
    return "\n".join(parts)


def _versions_line(rows: Sequence[Row]) -> str:
    """Every package version recorded by any cell; a package seen at two versions lists both."""
    seen: dict[str, set[str]] = {}
    for row in rows:
        for name, value in row.versions.items():
            seen.setdefault(name, set()).add(str(value))
    return ", ".join(f"{name} {' / '.join(sorted(values))}" for name, values in sorted(seen.items()))


def _other_figures(rows: Sequence[Row], conditions: Sequence[str]) -> str:
    body = []
    for condition in conditions:
        own = [row for row in rows if row.condition == condition]
        firsts = [row.metrics.get("first_success_step") for row in own]
        reached = [f for f in firsts if f is not None]
        median = f"{int(np.median(reached)):,}" if reached else "never"

        def mean(metric: str, decimals: int, rows_: Sequence[Row] = own) -> str:
            values = [row.metrics.get(metric) for row in rows_ if row.metrics.get(metric) is not None]
            return f"{np.mean(values):.{decimals}f}" if values else "n/a"

        body.append(
            [
                condition,
                f"{median} ({len(reached)}/{len(firsts)})",
                mean("train_contacts_per_1k", 2),
                mean("eval_hazard_rate", 2),
                mean("fit_seconds", 2),
                mean("steps_per_second", 0),
            ]
        )
    headers = [
        "condition",
        "steps to first success (median, runs that succeeded)",
        "training contacts per 1k steps",
        "evaluation hazard rate",
        "fit seconds",
        "training steps/s",
    ]
    return _markdown_table(headers, body)


CELL_COLUMNS = (
    "eval_return", "eval_success_rate", "eval_hazard_rate", "train_return", "train_episodes",
    "train_contacts",
    "train_contacts_lava", "train_contacts_ball", "train_contacts_wall", "train_contacts_per_1k",
    "first_success_step", "intrinsic_return", "heldout_accuracy", "heldout_balanced_accuracy", "env_accuracy",
    "env_balanced_accuracy", "fit_seconds", "train_seconds", "steps_per_second", "eval_seconds",
)  # fmt: skip


def write_csv(rows: Sequence[Row], folder: str | os.PathLike[str]) -> tuple[str, str]:
    """Write ``cells.csv`` (one row per cell) and ``summary.csv`` (IQM and interval per group).

    Returns:
        The two paths.
    """
    os.makedirs(folder, exist_ok=True)
    cells_path = os.path.join(folder, "cells.csv")
    with open(cells_path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["condition", "env_id", "seed", *CELL_COLUMNS, "wall_seconds", "key"])
        for row in sorted(rows, key=lambda r: (r.condition, r.env_id, r.seed)):
            writer.writerow([row.condition, row.env_id, row.seed, *(row.metrics.get(c) for c in CELL_COLUMNS),
                             round(row.wall_seconds, 2), row.key])  # fmt: skip
    summary_path = os.path.join(folder, "summary.csv")
    with open(summary_path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(Summary.__dataclass_fields__))
        writer.writeheader()
        for summary in summarise(rows):
            writer.writerow(asdict(summary))
    return cells_path, summary_path
