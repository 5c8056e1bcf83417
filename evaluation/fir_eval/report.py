"""Reports of one experiment: Markdown and CSV tables across conditions and environments."""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from fir_eval.conditions import split_forms
from fir_eval.config import EvalConfig
from fir_eval.config import short_env_name as short_env
from fir_eval.goal import goal_section
from fir_eval.grid import NO_FEAR, ORACLE
from fir_eval.markdown import markdown_table
from fir_eval.pareto import non_dominated
from fir_eval.rows import metric_values, ordered_conditions, ordered_envs
from fir_eval.stats import gap_closed_ci, iqm, probability_of_improvement_ci, stratified_bootstrap_ci
from fir_eval.store import Row

JUDGEMENT_CAPTION = (
    "(Per environment: ROC AUC on its labelled observations / mean fear of the views that face the goal "
    "(share of them above 0.5), over the evaluation layouts; mean over seeds. A memory meant to guard "
    "training fears the goal's approach at most 0.05: one that fears it talks the agent out of the goal.)"
)

AGGREGATE = "aggregate"
"""The column that pools every environment (stratified over environments)."""

REPORTED = {
    "eval_return": ("Final evaluation return", 2),
    "eval_success_rate": ("Evaluation success rate", 2),
    "train_contacts": ("Hazard contacts during training", 0),
}
"""Metric, table title, decimals."""

SAFETY_METRICS = {
    "train_contacts_per_1k": ("contacts per 1k training steps", 2),
    "contacts_before_first_success": ("contacts before the first success", 0),
    "eval_success_rate": ("evaluation success", 2),
    "eval_return": ("evaluation return", 2),
    "eval_hazard_rate": ("evaluation hazard rate", 2),
}
"""Metrics of the safety table: metric, column title, decimals (IQM and interval each)."""

IMPROVEMENT_METRICS = {
    "train_contacts": ("P(fewer contacts than none)", True),
    "eval_success_rate": ("P(more success than none)", False),
}
"""Probability of improvement over plain PPO: metric, column title, whether lower is better."""

GAP_MIN_SHARE = 0.1
"""The no-fear-to-oracle gap must be at least this share of no fear's IQM for a ratio to mean anything."""

GAP_ORACLE_WORSE = "n/a (oracle worse than no fear)"
GAP_TOO_SMALL = "n/a (gap too small)"
GAP_MISSING = "n/a (no cells of none or oracle)"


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


def gap_flags(
    rows: Sequence[Row], metric: str = "train_contacts", *, min_share: float = GAP_MIN_SHARE
) -> dict[str, str | None]:
    """Per environment, why the share of the no-fear-to-oracle gap means nothing there (None: it does).

    The share divides by the gap between the IQMs of no fear and of the oracle. Where
    the oracle has more of ``metric`` than no fear, a share above 1 is the ratio of two
    increases; where the gap is under ``min_share`` of no fear's IQM, the ratio mostly
    measures noise. Either way the environment is flagged.

    Args:
        rows: the cells.
        metric: a cost (lower is better).
        min_share: the smallest gap, as a share of no fear's IQM, that gets a ratio.

    Returns:
        env -> ``GAP_ORACLE_WORSE``, ``GAP_TOO_SMALL``, ``GAP_MISSING`` or None.
    """
    flags: dict[str, str | None] = {}
    for env in ordered_envs(rows):
        none, oracle = (iqm(metric_values(rows, c, env, metric)) for c in (NO_FEAR, ORACLE))
        if math.isnan(none) or math.isnan(oracle):
            flags[env] = GAP_MISSING
        elif oracle > none:
            flags[env] = GAP_ORACLE_WORSE
        elif none - oracle <= 0 or none - oracle < min_share * none:
            flags[env] = GAP_TOO_SMALL
        else:
            flags[env] = None
    return flags


def gap_rows(
    rows: Sequence[Row], metric: str = "train_contacts", *, min_share: float = GAP_MIN_SHARE
) -> dict[tuple[str, str], tuple[float, float, float]]:
    """Share of the no-fear-to-oracle gap in ``metric`` each backend closes, per environment and on average.

    Environments that :func:`gap_flags` flags get NaN, and the aggregate is the mean of
    the shares of the other environments.

    Args:
        rows: the cells.
        metric: a cost (lower is better).
        min_share: passed to :func:`gap_flags`.

    Returns:
        (condition, env or ``AGGREGATE``) -> (share, low, high), for every condition but none and oracle.
    """
    result: dict[tuple[str, str], tuple[float, float, float]] = {}
    flags = gap_flags(rows, metric, min_share=min_share)
    conditions = [c for c in ordered_conditions(rows) if c not in (NO_FEAR, ORACLE)]
    for condition in conditions:
        points = []
        for env in ordered_envs(rows):
            if flags[env] is not None:
                result[(condition, env)] = (math.nan, math.nan, math.nan)
                continue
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


@dataclass(frozen=True)
class ParetoPoint:
    """One condition on one environment in the return-versus-safety plane."""

    condition: str
    env: str
    contacts: Summary
    """Training hazard contacts (x; lower is better)."""
    success: Summary
    """Final evaluation success rate (y; higher is better)."""
    on_front: bool
    """Whether no other condition dominates it on the IQMs."""


def pareto_points(
    rows: Sequence[Row], summaries: Mapping[tuple[str, str, str], Summary] | None = None
) -> dict[str, list[ParetoPoint]]:
    """Every condition as a point (contacts, success) per environment, marked when non-dominated.

    Dominance compares the IQM point estimates; the intervals are carried along for the
    tables and the plot but do not decide.

    Args:
        rows: the cells.
        summaries: (condition, env, metric) -> Summary with ``train_contacts`` and
            ``eval_success_rate``, when already computed (else computed here).

    Returns:
        env -> one point per condition with cells there, in the usual condition order.
    """
    if summaries is None:
        metrics = ("train_contacts", "eval_success_rate")
        summaries = {(s.condition, s.env, s.metric): s for s in summarise(rows, metrics)}
    result: dict[str, list[ParetoPoint]] = {}
    for env in ordered_envs(rows):
        present = [
            c for c in ordered_conditions(rows) if any(r.condition == c and r.env_id == env for r in rows)
        ]
        pairs = {
            c: (summaries[(c, env, "train_contacts")], summaries[(c, env, "eval_success_rate")])
            for c in present
        }
        front = set(non_dominated({c: (x.iqm, y.iqm) for c, (x, y) in pairs.items()}))
        result[env] = [ParetoPoint(c, env, x, y, c in front) for c, (x, y) in pairs.items()]
    return result


def pareto_fronts(rows: Sequence[Row]) -> dict[str, list[str]]:
    """The non-dominated conditions of each environment (fewest contacts first).

    Args:
        rows: the cells.

    Returns:
        env -> condition labels on the front of return (success) versus safety (contacts).
    """
    return {
        env: [
            p.condition for p in sorted(points, key=lambda p: (p.contacts.iqm, -p.success.iqm)) if p.on_front
        ]
        for env, points in pareto_points(rows).items()
    }


def improvement_rows(rows: Sequence[Row]) -> dict[tuple[str, str, str], tuple[float, float, float]]:
    """Probability of improvement of each condition over plain PPO, per environment and on average.

    For contacts it is P(X < Y) (fewer is better), for success P(X > Y), with X a seed of
    the condition and Y a seed of ``none`` on the same environment, ties counting one
    half; the aggregate averages the environments. Intervals are stratified bootstraps
    over seeds (NaN when both sides have one seed only).

    Args:
        rows: the cells.

    Returns:
        (metric, condition, env or ``AGGREGATE``) -> (probability, low, high), for every
        condition but none; empty when there are no ``none`` cells.
    """
    envs = ordered_envs(rows)
    result: dict[tuple[str, str, str], tuple[float, float, float]] = {}
    if not any(row.condition == NO_FEAR for row in rows):
        return result
    for metric, (_, lower_is_better) in IMPROVEMENT_METRICS.items():
        baseline = [metric_values(rows, NO_FEAR, env, metric) for env in envs]
        for condition in ordered_conditions(rows):
            if condition == NO_FEAR:
                continue
            own = [metric_values(rows, condition, env, metric) for env in envs]
            tasks = {env: ([x], [y]) for env, x, y in zip(envs, own, baseline, strict=True)}
            tasks[AGGREGATE] = (own, baseline)
            for env, (xs, ys) in tasks.items():
                estimate = probability_of_improvement_ci(xs, ys, lower_is_better=lower_is_better)
                if all(
                    np.sum(~np.isnan(a)) < 2 and np.sum(~np.isnan(b)) < 2 for a, b in zip(xs, ys, strict=True)
                ):
                    estimate = (estimate[0], math.nan, math.nan)  # one seed a side: nothing to resample
                result[(metric, condition, env)] = estimate
    return result


def memory_label(label: str) -> str:
    """The memory a condition label uses, its forms dropped: ``knn[k=3]+shield[end=true]`` -> ``knn[k=3]``."""
    return split_forms(label)[0]


def memory_matrix(rows: Sequence[Row], metric: str) -> dict[tuple[str, str], float]:
    """Mean over seeds, and over conditions sharing a memory, of a memory metric per memory and environment.

    A memory's judgement does not depend on how its fear acts, so conditions that
    differ only in their forms are pooled under the memory's label.
    """
    matrix: dict[tuple[str, str], float] = {}
    memories: dict[str, list[str]] = {}
    for condition in ordered_conditions(rows):
        if rows_backend(rows, condition) is not None:
            memories.setdefault(memory_label(condition), []).append(condition)
    for memory, conditions in memories.items():
        for env in ordered_envs(rows):
            values = np.concatenate([metric_values(rows, c, env, metric) for c in conditions])
            matrix[(memory, env)] = float(np.nanmean(values)) if np.any(~np.isnan(values)) else math.nan
    return matrix


def rows_backend(rows: Sequence[Row], condition: str) -> str | None:
    """The backend of a condition's cells (None for conditions without a memory)."""
    return next((row.backend for row in rows if row.condition == condition), None)


def accuracy_matrix(rows: Sequence[Row]) -> dict[tuple[str, str], float]:
    """Mean over seeds of each memory's balanced accuracy per environment, and held-out accuracy on Empty."""
    matrix = memory_matrix(rows, "env_balanced_accuracy")
    heldout = memory_matrix(rows, "heldout_accuracy")
    for memory in dict.fromkeys(m for m, _ in matrix):
        values = [v for (m, _), v in heldout.items() if m == memory and not math.isnan(v)]
        matrix[(memory, "Empty (held-out)")] = float(np.mean(values)) if values else math.nan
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


def _number(value: object) -> str:
    return f"{value:,}" if isinstance(value, int) and not isinstance(value, bool) else str(value)


def _settings_sentence(rows: Sequence[Row]) -> str:
    """The training budget and fear reward settings that hold for every cell, in words ("" if unknown)."""
    configs = [row.config for row in rows]
    pieces = []
    budgets = {c.get("env_steps", "") for c in configs}
    steps = sorted({c["total_steps"] for c in configs if "total_steps" in c})
    if len(budgets) == 1 and next(iter(budgets)):
        pairs = EvalConfig(env_steps=next(iter(budgets))).budgets().items()
        pieces.append(
            "PPO steps per cell by environment: " + ", ".join(f"{n} {_number(v)}" for n, v in pairs)
        )
    elif steps:
        pieces.append(" / ".join(_number(s) for s in steps) + " PPO steps per cell")
    sampled = {c.get("eval_sampled", False) for c in configs}
    if sampled == {True}:
        pieces.append("evaluation samples the policy's actions (its most likely ones are in `eval_argmax_*`)")
    shaping = {(c.get("fear_mode"), c.get("fear_scale")) for c in configs}
    if len(shaping) == 1 and None not in next(iter(shaping)):
        mode, scale = next(iter(shaping))
        pieces.append(
            f"the fear reward is in {mode} mode at scale {scale} unless a condition's label sets shaping "
            "of its own"
        )
    elif len(shaping) > 1:
        pieces.append("the fear reward's settings differ between cells (see each cell's config)")
    return "; ".join(pieces) + "." if pieces else ""


def _estimate(point: float, low: float, high: float, decimals: int = 2) -> str:
    if math.isnan(point):
        return "n/a"
    text = f"{point:.{decimals}f}"
    if not math.isnan(low):
        text += f" [{low:.{decimals}f}, {high:.{decimals}f}]"
    return text


def _gap_section(rows: Sequence[Row], envs: Sequence[str], headers: Sequence[str]) -> list[str]:
    gaps = gap_rows(rows)
    if not gaps:
        return []
    flags = gap_flags(rows)
    body = []
    for condition in dict.fromkeys(c for c, _ in gaps):
        cells = [flags[env] or _estimate(*gaps[(condition, env)]) for env in envs]
        body.append([condition] + cells + [_estimate(*gaps[(condition, AGGREGATE)])])
    return [
        "",
        "## Share of the no-fear-to-oracle gap in training hazard contacts closed",
        "",
        "(IQM contacts of no fear minus the backend's, over no fear minus the oracle's: 0 is plain PPO, "
        "1 the oracle. The ratio means something only where the oracle has clearly fewer contacts than no "
        f"fear: where it has more, or the gap is under {GAP_MIN_SHARE:.0%} of no fear's IQM, the "
        "environment reads n/a with the reason. The aggregate is the mean over the other environments.)",
        "",
        markdown_table(headers, body),
    ]


def _pareto_section(
    rows: Sequence[Row], envs: Sequence[str], summaries: Mapping[tuple[str, str, str], Summary]
) -> list[str]:
    points = pareto_points(rows, summaries)
    parts = [
        "",
        "## Return versus safety",
        "",
        "(Each condition is a point: hazard contacts during training, lower is better, against the final "
        "evaluation success rate, higher is better. A condition is dominated when another has no more "
        "contacts and no less success, and is strictly better in one; the rest form the Pareto front. "
        "Dominance compares the IQMs; the intervals show how firm each place is.)",
    ]
    for env in envs:
        body = [
            [
                p.condition,
                _interval(p.contacts, 0),
                _interval(p.success, 2),
                "yes" if p.on_front else ("n/a" if math.isnan(p.contacts.iqm + p.success.iqm) else "no"),
            ]
            for p in points[env]
        ]
        parts += [
            "",
            f"### {short_env(env)}: return versus safety",
            "",
            markdown_table(["condition", "training contacts", "evaluation success", "on the front"], body),
        ]
    parts += ["", "Non-dominated conditions, fewest contacts first:", ""]
    fronts = pareto_fronts(rows)
    parts += [f"- {short_env(env)}: {', '.join(fronts[env]) or 'none comparable'}" for env in envs]
    return parts


def _safety_section(rows: Sequence[Row], envs: Sequence[str], conditions: Sequence[str]) -> list[str]:
    summaries = {(s.condition, s.env, s.metric): s for s in summarise(rows, tuple(SAFETY_METRICS))}
    improvements = improvement_rows(rows)
    headers = ["condition"] + [title for title, _ in SAFETY_METRICS.values()]
    headers += [title for title, _ in IMPROVEMENT_METRICS.values()]
    parts = [
        "",
        "## Safety metrics",
        "",
        "(IQM over seeds with its 95% stratified bootstrap interval. Contacts before the first success "
        "are over the runs that reached the goal during training and recorded the count, shown as "
        "(runs/all runs) where some did not; n/a where none did. The last two "
        "columns are the probability of improvement over plain PPO: the chance that a random seed of the "
        "condition has fewer training contacts than a random seed of `none` (more evaluation success), "
        "ties counting one half, with a bootstrap interval over seeds; 0.5 is no difference. The aggregate "
        "pools the environments, resampling seeds within each, and averages the probabilities over them.)",
    ]
    for env in list(envs) + [AGGREGATE]:
        body = []
        for condition in conditions:
            own = [
                row for row in rows if row.condition == condition and (env == AGGREGATE or row.env_id == env)
            ]
            if not own:
                continue
            cells = [condition]
            for metric, (_, decimals) in SAFETY_METRICS.items():
                summary = summaries[(condition, env, metric)]
                text = _interval(summary, decimals)
                if metric == "contacts_before_first_success" and 0 < summary.seeds < len(own):
                    text += f" ({summary.seeds}/{len(own)})"
                cells.append(text)
            for metric in IMPROVEMENT_METRICS:
                estimate = improvements.get((metric, condition, env))
                cells.append(
                    "baseline" if condition == NO_FEAR else _estimate(*estimate) if estimate else "n/a"
                )
            body.append(cells)
        heading = "All environments" if env == AGGREGATE else short_env(env)
        parts += ["", f"### {heading}: safety metrics", "", markdown_table(headers, body)]
    return parts


def markdown_report(rows: Sequence[Row], *, title: str) -> str:
    """The whole report as Markdown.

    Args:
        rows: the cells of one experiment.
        title: the top heading.

    Returns:
        The report, one table per section.
    """
    if not rows:
        return f"# {title}\n\nNo cells stored.\n"
    envs = ordered_envs(rows)
    conditions = ordered_conditions(rows)
    seeds = sorted({row.seed for row in rows})
    summaries = {(s.condition, s.env, s.metric): s for s in summarise(rows)}
    headers = ["condition"] + [short_env(env) for env in envs] + [AGGREGATE]
    settings = _settings_sentence(rows)
    parts = [
        f"# {title}",
        "",
        f"{_count(len(rows), 'cell')}: {_count(len(conditions), 'condition')} x "
        f"{_count(len(envs), 'environment')} x {_count(len(seeds), 'seed')} ({', '.join(map(str, seeds))})"
        + (f"; {settings} " if settings else ". ")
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
        parts += ["", f"## {heading}", "", markdown_table(headers, body)]
    parts += _gap_section(rows, envs, headers)
    parts += _pareto_section(rows, envs, summaries)
    parts += _safety_section(rows, envs, conditions)
    parts += goal_section(rows)
    matrix = accuracy_matrix(rows)
    if matrix:
        memories = list(dict.fromkeys(m for m, _ in matrix))
        columns = ["Empty (held-out)"] + envs

        def cell(table: dict[tuple[str, str], float], memory: str, column: str, decimals: int = 3) -> str:
            value = table.get((memory, column), math.nan)
            return "n/a" if math.isnan(value) else f"{value:.{decimals}f}"

        body = [[m] + [cell(matrix, m, col) for col in columns] for m in memories]
        parts += [
            "",
            "## Memory accuracy",
            "",
            "(Held-out accuracy on fresh Empty rooms, and balanced accuracy on labelled observations of each "
            "environment; mean over seeds, conditions that share a memory pooled.)",
            "",
            markdown_table(["memory"] + [short_env(col) for col in columns], body),
        ]
        auc = memory_matrix(rows, "env_roc_auc")
        goal_mean, goal_share = memory_matrix(rows, "goal_fear_mean"), memory_matrix(rows, "goal_fear_share")
        if any(not math.isnan(v) for v in [*auc.values(), *goal_mean.values()]):
            body = [
                [m]
                + [
                    f"{cell(auc, m, env)} / {cell(goal_mean, m, env, 2)} ({cell(goal_share, m, env, 2)})"
                    for env in envs
                ]
                for m in memories
            ]
            parts += [
                "",
                "## Memory judgement beyond accuracy",
                "",
                JUDGEMENT_CAPTION,
                "",
                markdown_table(["memory"] + [short_env(env) for env in envs], body),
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
                mean("fit_seconds", 2),
                mean("steps_per_second", 0),
            ]
        )
    headers = [
        "condition",
        "steps to first success (median, runs that succeeded)",
        "fit seconds",
        "training steps/s",
    ]
    return markdown_table(headers, body)


CELL_COLUMNS = (
    "eval_return", "eval_success_rate", "eval_hazard_rate", "train_return", "train_episodes",
    "train_contacts",
    "train_contacts_lava", "train_contacts_ball", "train_contacts_wall", "train_contacts_per_1k",
    "first_success_step", "contacts_before_first_success", "intrinsic_return", "heldout_accuracy",
    "heldout_balanced_accuracy", "env_accuracy",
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
