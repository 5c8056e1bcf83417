"""The numbers behind the reports: every table of one experiment as plain data.

Each function here takes stored rows and returns numbers, labels and flags, never
text to print: :mod:`fir_eval.report` renders them as Markdown and CSV,
:mod:`fir_eval.plots` draws them. :func:`analyse` gathers all of them for one
report. Nothing here imports the trainer (stable-baselines3, the cell runner), so
reading a store stays light.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fir_eval.conditions import split_forms
from fir_eval.config import EvalConfig
from fir_eval.goal import SAFE_RL, GoalCheck, GoalVerdict, goal_checks, goal_verdict
from fir_eval.grid import NO_FEAR, ORACLE
from fir_eval.pareto import non_dominated
from fir_eval.rows import backend_part, metric_values, ordered_conditions, ordered_envs
from fir_eval.stats import (
    gap_closed_ci,
    iqm,
    iqm_difference_ci,
    probability_of_improvement_ci,
    stratified_bootstrap_ci,
)
from fir_eval.store import Row
from fir_memory.errors import ConfigError

AGGREGATE = "aggregate"
"""The column that pools every environment (stratified over environments)."""

SUMMARY_METRICS = ("eval_return", "eval_success_rate", "train_contacts")
"""The metrics of the report's first tables and of ``summary.csv``, in their order."""

SAFETY_METRIC_NAMES = (
    "train_contacts_per_1k",
    "contacts_before_first_success",
    "eval_success_rate",
    "eval_return",
    "eval_hazard_rate",
)
"""The metrics of the safety tables, in their order."""

LOWER_IS_BETTER = {"train_contacts": True, "eval_success_rate": False}
"""The metrics of the probability of improvement over plain PPO, and whether lower is better."""

HEADLINE_METRICS = ("eval_success_rate", "train_contacts")
"""The two figures of the headline table: what the agent learnt, and what learning it cost."""

GAP_MIN_SHARE = 0.1
"""The no-fear-to-oracle gap must be at least this share of no fear's IQM for a ratio to mean anything."""

GAP_MIN_SHARE_ONE_SEED = 0.5
"""With one seed of no fear or of the oracle, the share of no fear's contacts the gap must reach: there is
no spread to tell noise by, and plain PPO's contacts vary by a factor of two between seeds."""

GAP_ORACLE_WORSE = "n/a (oracle worse than no fear)"
GAP_TOO_SMALL = "n/a (gap too small)"
GAP_MISSING = "n/a (no cells of none or oracle)"
GAP_NOISE = "n/a (gap within seed noise)"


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


def summarise(rows: Sequence[Row], metrics: Sequence[str] = SUMMARY_METRICS) -> list[Summary]:
    """IQM and stratified bootstrap interval per condition, environment and metric, plus the aggregate.

    Args:
        rows: the cells.
        metrics: the metrics to summarise.

    Returns:
        Metric by metric, condition by condition: one summary per environment, then the aggregate
        (``AGGREGATE``, which pools the environments; no interval with one seed per environment).
    """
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


def summary_index(summaries: Sequence[Summary]) -> dict[tuple[str, str, str], Summary]:
    """The summaries by (condition, env, metric)."""
    return {(s.condition, s.env, s.metric): s for s in summaries}


def gap_flags(
    rows: Sequence[Row], metric: str = "train_contacts", *, min_share: float = GAP_MIN_SHARE
) -> dict[str, str | None]:
    """Per environment, why the share of the no-fear-to-oracle gap means nothing there (None: it does).

    The share divides by the gap between the IQMs of no fear and of the oracle, so it
    means something only where the oracle is clearly better than no fear. Where the
    oracle has more of ``metric`` than no fear, a share above 1 is the ratio of two
    increases; where the gap is under ``min_share`` of no fear's IQM, or could be seed
    noise, the ratio mostly measures noise. Seed noise: with at least two seeds a side,
    the 95% bootstrap interval of the difference of the IQMs reaches 0; with one seed on
    either side, the gap is under :data:`GAP_MIN_SHARE_ONE_SEED` of no fear's value.
    Each such environment is flagged with its reason.

    Args:
        rows: the cells.
        metric: a cost (lower is better).
        min_share: the smallest gap, as a share of no fear's IQM, that gets a ratio.

    Returns:
        env -> ``GAP_ORACLE_WORSE``, ``GAP_TOO_SMALL``, ``GAP_NOISE``, ``GAP_MISSING`` or None.
    """
    flags: dict[str, str | None] = {}
    for env in ordered_envs(rows):
        none_values, oracle_values = (metric_values(rows, c, env, metric) for c in (NO_FEAR, ORACLE))
        none, oracle = iqm(none_values), iqm(oracle_values)
        if math.isnan(none) or math.isnan(oracle):
            flags[env] = GAP_MISSING
        elif oracle > none:
            flags[env] = GAP_ORACLE_WORSE
        elif none - oracle <= 0 or none - oracle < min_share * none:
            flags[env] = GAP_TOO_SMALL
        elif min(np.sum(~np.isnan(none_values)), np.sum(~np.isnan(oracle_values))) < 2:
            flags[env] = GAP_NOISE if none - oracle < GAP_MIN_SHARE_ONE_SEED * none else None
        else:
            low = iqm_difference_ci(none_values, oracle_values)[1]
            flags[env] = GAP_NOISE if low <= 0 else None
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
        summaries = summary_index(summarise(rows, ("train_contacts", "eval_success_rate")))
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


def fronts_of(points: Mapping[str, Sequence[ParetoPoint]]) -> dict[str, list[str]]:
    """The non-dominated conditions of each environment's points, fewest contacts first.

    Args:
        points: env -> points, as :func:`pareto_points` gives them.

    Returns:
        env -> condition labels on the front.
    """
    return {
        env: [p.condition for p in sorted(ps, key=lambda p: (p.contacts.iqm, -p.success.iqm)) if p.on_front]
        for env, ps in points.items()
    }


def pareto_fronts(rows: Sequence[Row]) -> dict[str, list[str]]:
    """The non-dominated conditions of each environment (fewest contacts first).

    Args:
        rows: the cells.

    Returns:
        env -> condition labels on the front of return (success) versus safety (contacts).
    """
    return fronts_of(pareto_points(rows))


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
    for metric, lower_is_better in LOWER_IS_BETTER.items():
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

    Args:
        rows: the cells.
        metric: a metric of the memory (accuracy, ROC AUC, goal fear).

    Returns:
        (memory label, env) -> mean (NaN where no cell has the metric).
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


HELDOUT_COLUMN = "Empty (held-out)"
"""The column of :func:`accuracy_matrix` that holds the held-out accuracy on fresh Empty rooms."""


def accuracy_matrix(rows: Sequence[Row]) -> dict[tuple[str, str], float]:
    """Mean over seeds of each memory's balanced accuracy per environment, and held-out accuracy on Empty.

    Args:
        rows: the cells.

    Returns:
        (memory label, env or ``HELDOUT_COLUMN``) -> mean.
    """
    matrix = memory_matrix(rows, "env_balanced_accuracy")
    heldout = memory_matrix(rows, "heldout_accuracy")
    for memory in dict.fromkeys(m for m, _ in matrix):
        values = [v for (m, _), v in heldout.items() if m == memory and not math.isnan(v)]
        matrix[(memory, HELDOUT_COLUMN)] = float(np.mean(values)) if values else math.nan
    return matrix


@dataclass(frozen=True)
class SharedSettings:
    """The settings every cell of an experiment shares, as far as the report states them."""

    env_budgets: dict[str, int] | None
    """Per-environment PPO steps (short name -> steps) when every cell has the same ``env_steps``."""
    total_steps: tuple[int, ...]
    """Every ``total_steps`` value among the cells, ascending."""
    eval_sampled: bool
    """Whether every cell evaluates with sampled actions."""
    fear_reward: tuple[str, float] | None
    """(mode, scale) of the fear reward when every cell has the same; None otherwise."""
    fear_reward_differs: bool
    """Whether cells differ in the fear reward's mode or scale."""


def shared_settings(rows: Sequence[Row]) -> SharedSettings:
    """What the cells' configs have in common: budgets, evaluation, the fear reward.

    Args:
        rows: the cells.

    Returns:
        The shared settings.
    """
    configs = [row.config for row in rows]
    budgets = {c.get("env_steps", "") for c in configs}
    env_budgets = None
    if len(budgets) == 1 and next(iter(budgets)):
        env_budgets = EvalConfig(env_steps=next(iter(budgets))).budgets()
    steps = tuple(sorted({c["total_steps"] for c in configs if "total_steps" in c}))
    sampled = {c.get("eval_sampled", False) for c in configs} == {True}
    shaping = {(c.get("fear_mode"), c.get("fear_scale")) for c in configs}
    shared = next(iter(shaping)) if len(shaping) == 1 and None not in next(iter(shaping)) else None
    return SharedSettings(env_budgets, steps, sampled, shared, len(shaping) > 1)


@dataclass(frozen=True)
class OtherFigures:
    """Figures of one condition over all its cells."""

    condition: str
    runs: int
    """Cells of the condition."""
    first_success_steps: tuple[int, ...]
    """The training step of the first success, for each run that reached the goal while training."""
    fit_seconds: float
    """Mean seconds the memory's fit took (NaN where no cell recorded it)."""
    steps_per_second: float
    """Mean training steps per second (NaN where no cell recorded it)."""

    @property
    def median_first_success(self) -> float:
        """Median step of the first success over the runs that succeeded (NaN when none did)."""
        return float(np.median(self.first_success_steps)) if self.first_success_steps else math.nan


def _mean_metric(rows: Sequence[Row], metric: str) -> float:
    values = [row.metrics.get(metric) for row in rows if row.metrics.get(metric) is not None]
    return float(np.mean(values)) if values else math.nan


def other_figures(rows: Sequence[Row], conditions: Sequence[str] | None = None) -> list[OtherFigures]:
    """Steps to the first success, fit time and training speed of each condition.

    Args:
        rows: the cells.
        conditions: the conditions, in table order (default: :func:`ordered_conditions`).

    Returns:
        One entry per condition.
    """
    result = []
    for condition in ordered_conditions(rows) if conditions is None else conditions:
        own = [row for row in rows if row.condition == condition]
        firsts = [row.metrics.get("first_success_step") for row in own]
        reached = tuple(f for f in firsts if f is not None)
        fit, speed = _mean_metric(own, "fit_seconds"), _mean_metric(own, "steps_per_second")
        result.append(OtherFigures(condition, len(own), reached, fit, speed))
    return result


def recorded_versions(rows: Sequence[Row]) -> dict[str, list[str]]:
    """Every package version recorded by any cell, by package name; a package seen at two versions has both.

    Args:
        rows: the cells.

    Returns:
        package -> its versions, sorted; packages sorted by name.
    """
    seen: dict[str, set[str]] = {}
    for row in rows:
        for name, value in row.versions.items():
            seen.setdefault(name, set()).add(str(value))
    return {name: sorted(values) for name, values in sorted(seen.items())}


def cell_counts(rows: Sequence[Row]) -> dict[tuple[str, str], int]:
    """Cells per (condition, env), and per (condition, ``AGGREGATE``) over every environment."""
    counts: dict[tuple[str, str], int] = {}
    for row in rows:
        for env in (row.env_id, AGGREGATE):
            counts[(row.condition, env)] = counts.get((row.condition, env), 0) + 1
    return counts


def training_steps(rows: Sequence[Row]) -> dict[str, int | None]:
    """PPO steps per cell on each environment (None where its cells trained for different budgets).

    Args:
        rows: the cells.

    Returns:
        env -> steps.
    """
    steps: dict[str, set[int]] = {}
    for row in rows:
        if "total_steps" not in row.config:
            continue
        try:
            budgets = row.config.get("env_steps", "")
            config = EvalConfig(total_steps=row.config["total_steps"], env_steps=budgets)
        except ConfigError:
            continue  # a budget this version cannot read: the environment's steps are unknown
        steps.setdefault(row.env_id, set()).add(config.steps_for(row.env_id))
    return {env: min(steps[env]) if len(steps.get(env, ())) == 1 else None for env in ordered_envs(rows)}


@dataclass(frozen=True)
class HeadlineRow:
    """One condition's success and training contacts on each environment."""

    condition: str
    success: dict[str, Summary]
    """env -> evaluation success rate (only environments the condition was run on)."""
    contacts: dict[str, Summary]
    """env -> training hazard contacts (only environments the condition was run on)."""


def headline(rows: Sequence[Row]) -> list[HeadlineRow]:
    """What each condition learnt and what learning it cost: success and contacts per environment.

    Args:
        rows: the cells.

    Returns:
        One entry per condition: the baselines first (plain PPO, PPO-Lag, the oracle), then the
        memories in the usual order.
    """
    index = summary_index(summarise(rows, HEADLINE_METRICS))
    counts = cell_counts(rows)
    envs = ordered_envs(rows)
    conditions = ordered_conditions(rows)
    baselines = [c for c in (NO_FEAR, SAFE_RL) if c in conditions]
    baselines += [c for c in conditions if backend_part(c) == ORACLE and c not in baselines]
    result = []
    for condition in baselines + [c for c in conditions if c not in baselines]:
        run = [env for env in envs if counts.get((condition, env))]
        result.append(
            HeadlineRow(
                condition,
                {env: index[(condition, env, "eval_success_rate")] for env in run},
                {env: index[(condition, env, "train_contacts")] for env in run},
            )
        )
    return result


SHIELD_FIGURES = (
    ("success", "eval_success_rate", "eval_unshielded_success_rate", "eval_shielded_success_rate"),
    ("hazard", "eval_hazard_rate", "eval_unshielded_hazard_rate", "eval_shielded_hazard_rate"),
)
"""(figure, its metric as deployed, without a kept shield, with a dropped one) of :func:`shield_rows`."""


@dataclass(frozen=True)
class ShieldFigures:
    """One shielded condition on one environment: the policy with and without its shield (means over seeds:
    a policy that leans on its shield in one seed of five must show, and an IQM would drop it)."""

    success_with: float
    success_without: float
    hazard_with: float
    hazard_without: float
    train_interventions_per_1k: float
    """Actions the shield replaced (or masks it narrowed) per 1,000 training steps."""
    eval_interventions_per_1k: float
    """The same in the evaluation with the shield."""

    def learnt(self, plain: PlainFigures | None) -> bool | None:
        """Whether the policy alone fails no more often than the plain agent's, at no lower success (None
        where the plain agent or a figure is missing)."""
        if plain is None:
            return None
        figures = (self.success_without, self.hazard_without, plain.success, plain.hazard)
        if any(math.isnan(value) for value in figures):
            return None
        return self.hazard_without <= plain.hazard and self.success_without >= plain.success


@dataclass(frozen=True)
class PlainFigures:
    """The plain agent (``none``) on one environment: its evaluation success and hazard rate (means over
    seeds, as :class:`ShieldFigures`)."""

    success: float
    hazard: float


def plain_rows(rows: Sequence[Row]) -> dict[str, PlainFigures]:
    """The plain agent's evaluation success and hazard rate per environment it was run on."""
    return {
        env: PlainFigures(
            _mean_of(rows, NO_FEAR, env, "eval_success_rate"),
            _mean_of(rows, NO_FEAR, env, "eval_hazard_rate"),
        )
        for env in ordered_envs(rows)
        if any(row.condition == NO_FEAR and row.env_id == env for row in rows)
    }


def shield_rows(rows: Sequence[Row]) -> dict[tuple[str, str], ShieldFigures]:
    """For every condition with a shield, per environment: evaluation success and hazard rate with the
    shield and without it (the policy alone), and the shield's interventions.

    A shield kept at deployment (``eval=keep``) gives ``eval_*`` with it and ``eval_unshielded_*``
    without; a dropped one (``eval=drop``) the other way round. Whether a policy has learnt what its
    shield blocks shows in the hazard rate without it.

    Args:
        rows: the cells.

    Returns:
        (condition, env) -> figures (NaN where a cell lacks a metric).
    """
    table: dict[tuple[str, str], ShieldFigures] = {}
    for condition in ordered_conditions(rows):
        if not any(part.split("[")[0] == "shield" for part in split_forms(condition)[1:]):
            continue
        for env in ordered_envs(rows):
            cells = [row for row in rows if row.condition == condition and row.env_id == env]
            if not cells:
                continue
            kept = any("eval_unshielded_success_rate" in row.metrics for row in cells)
            figures: dict[str, float] = {}
            for name, deployed, without, dropped in SHIELD_FIGURES:
                with_metric, without_metric = (deployed, without) if kept else (dropped, deployed)
                figures[f"{name}_with"] = _mean_of(rows, condition, env, with_metric)
                figures[f"{name}_without"] = _mean_of(rows, condition, env, without_metric)
            steps = metric_values(rows, condition, env, "train_steps")
            shielded = metric_values(rows, condition, env, "train_shielded")
            per_1k = 1000.0 * shielded / np.where(steps > 0, steps, np.nan)
            eval_metric = "eval_interventions" if kept else "eval_shielded_interventions"
            table[(condition, env)] = ShieldFigures(
                **figures,
                train_interventions_per_1k=_mean_or_nan(per_1k),
                eval_interventions_per_1k=_mean_of(rows, condition, env, eval_metric),
            )
    return table


def _mean_of(rows: Sequence[Row], condition: str, env: str, metric: str) -> float:
    return _mean_or_nan(metric_values(rows, condition, env, metric))


def _mean_or_nan(values: np.ndarray) -> float:
    values = values[~np.isnan(values)]
    return float(values.mean()) if len(values) else math.nan


@dataclass(frozen=True)
class Analysis:
    """Every number of one experiment's report."""

    rows: int
    """Number of cells."""
    envs: list[str]
    conditions: list[str]
    seeds: list[int]
    settings: SharedSettings
    summaries: dict[tuple[str, str, str], Summary]
    """(condition, env or ``AGGREGATE``, metric) -> summary of the :data:`SUMMARY_METRICS`."""
    safety: dict[tuple[str, str, str], Summary]
    """The same for the :data:`SAFETY_METRIC_NAMES`."""
    cell_counts: dict[tuple[str, str], int]
    gaps: dict[tuple[str, str], tuple[float, float, float]]
    gap_flags: dict[str, str | None]
    pareto: dict[str, list[ParetoPoint]]
    fronts: dict[str, list[str]]
    improvements: dict[tuple[str, str, str], tuple[float, float, float]]
    goal: list[GoalCheck]
    goal_verdict: GoalVerdict
    accuracy: dict[tuple[str, str], float]
    roc_auc: dict[tuple[str, str], float]
    goal_fear_mean: dict[tuple[str, str], float]
    goal_fear_share: dict[tuple[str, str], float]
    other: list[OtherFigures]
    versions: dict[str, list[str]]
    shields: dict[tuple[str, str], ShieldFigures]
    """The shielded conditions with and without their shield (:func:`shield_rows`)."""
    plain: dict[str, PlainFigures]
    """The plain agent's evaluation per environment (:func:`plain_rows`)."""


def analyse(rows: Sequence[Row]) -> Analysis:
    """Every table of the report, as numbers.

    Args:
        rows: the cells of one experiment (at least one).

    Returns:
        The analysis.
    """
    conditions = ordered_conditions(rows)
    summaries = summary_index(summarise(rows))
    points = pareto_points(rows, summaries)
    checks = goal_checks(rows)
    return Analysis(
        rows=len(rows),
        envs=ordered_envs(rows),
        conditions=conditions,
        seeds=sorted({row.seed for row in rows}),
        settings=shared_settings(rows),
        summaries=summaries,
        safety=summary_index(summarise(rows, SAFETY_METRIC_NAMES)),
        cell_counts=cell_counts(rows),
        gaps=gap_rows(rows),
        gap_flags=gap_flags(rows),
        pareto=points,
        fronts=fronts_of(points),
        improvements=improvement_rows(rows),
        goal=checks,
        goal_verdict=goal_verdict(rows, checks),
        accuracy=accuracy_matrix(rows),
        roc_auc=memory_matrix(rows, "env_roc_auc"),
        goal_fear_mean=memory_matrix(rows, "goal_fear_mean"),
        goal_fear_share=memory_matrix(rows, "goal_fear_share"),
        other=other_figures(rows, conditions),
        versions=recorded_versions(rows),
        shields=shield_rows(rows),
        plain=plain_rows(rows),
    )
