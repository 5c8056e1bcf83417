"""Reports of one experiment: the numbers of :mod:`fir_eval.analysis` as Markdown and CSV tables.

:func:`markdown_report` is the whole report, :func:`brief_report` the headline table
that ``make demo`` prints, :func:`write_csv` the two CSV files. Every figure comes
from :mod:`fir_eval.analysis`; this module only words and lays them out. The
analysis names are also importable from here, as they were before the split.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict

from fir_eval.analysis import (
    AGGREGATE,
    GAP_MIN_SHARE,
    GAP_MIN_SHARE_ONE_SEED,
    GAP_MISSING,
    GAP_NOISE,
    GAP_ORACLE_WORSE,
    GAP_TOO_SMALL,
    HELDOUT_COLUMN,
    Analysis,
    HeadlineRow,
    ParetoPoint,
    SharedSettings,
    Summary,
    accuracy_matrix,
    analyse,
    gap_flags,
    gap_rows,
    headline,
    improvement_rows,
    memory_label,
    memory_matrix,
    pareto_fronts,
    pareto_points,
    rows_backend,
    summarise,
    training_steps,
)
from fir_eval.config import short_env_name as short_env
from fir_eval.goal import (
    CONTACT_SHARE,
    MIN_SUCCESS,
    SAFE_RL,
    STUDY_GOAL,
    Goal,
    GoalCheck,
    GoalVerdict,
    goal_checks,
    goal_of,
    goal_verdict,
)
from fir_eval.grid import NO_FEAR, ORACLE
from fir_eval.markdown import markdown_table, md_code, md_text
from fir_eval.rows import backend_part
from fir_eval.store import Row
from fir_eval.tasks import TASKS, control_task

__all__ = [
    "AGGREGATE",
    "GAP_MIN_SHARE",
    "GAP_MISSING",
    "GAP_NOISE",
    "GAP_ORACLE_WORSE",
    "GAP_TOO_SMALL",
    "ParetoPoint",
    "Summary",
    "accuracy_matrix",
    "brief_report",
    "gap_flags",
    "gap_rows",
    "goal_section",
    "improvement_rows",
    "markdown_report",
    "memory_label",
    "memory_matrix",
    "pareto_fronts",
    "pareto_points",
    "rows_backend",
    "summarise",
    "write_csv",
    "write_report",
]

JUDGEMENT_CAPTION = (
    "(Per environment: ROC AUC on its labelled observations / mean fear of the views that face the goal "
    "(share of them above 0.5), over the evaluation layouts; mean over seeds. A memory meant to guard "
    "training fears the goal's approach at most 0.05: one that fears it talks the agent out of the goal.)"
)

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

NOT_RUN = "not run"
"""What a verdict against a baseline reads where the baseline was not run."""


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


def _learner(envs: Sequence[str]) -> str:
    """The learner that trained on ``envs``: PPO on MiniGrid, a control task's own algorithm ("PPO/SAC" if
    they differ)."""
    names = []
    for env in envs:
        name = "PPO"
        if env in TASKS:
            try:
                name = control_task(env).algorithm.upper()
            except ModuleNotFoundError:  # its simulator is not installed here: say no more than "training"
                name = "training"
        names.append(name)
    return "/".join(dict.fromkeys(names)) or "PPO"


def _settings_sentence(settings: SharedSettings, envs: Sequence[str] = ()) -> str:
    """The training budget and fear reward settings that hold for every cell, in words ("" if unknown)."""
    pieces = []
    learner = _learner(envs)
    if settings.env_budgets:
        pieces.append(
            f"{learner} steps per cell by environment: "
            + ", ".join(f"{n} {_number(v)}" for n, v in settings.env_budgets.items())
        )
    elif settings.total_steps:
        pieces.append(" / ".join(_number(s) for s in settings.total_steps) + f" {learner} steps per cell")
    if settings.eval_sampled:
        pieces.append("evaluation samples the policy's actions (its most likely ones are in `eval_argmax_*`)")
    if settings.fear_reward is not None:
        mode, scale = settings.fear_reward
        pieces.append(
            f"the fear reward is in {mode} mode at scale {scale} unless a condition's label sets shaping "
            "of its own"
        )
    elif settings.fear_reward_differs:
        pieces.append("the fear reward's settings differ between cells (see each cell's config)")
    return "; ".join(pieces) + "." if pieces else ""


def _estimate(point: float, low: float, high: float, decimals: int = 2) -> str:
    if math.isnan(point):
        return "n/a"
    text = f"{point:.{decimals}f}"
    if not math.isnan(low):
        text += f" [{low:.{decimals}f}, {high:.{decimals}f}]"
    return text


def _gap_section(analysis: Analysis, headers: Sequence[str]) -> list[str]:
    gaps, flags = analysis.gaps, analysis.gap_flags
    if not gaps:
        return []
    body = []
    for condition in dict.fromkeys(c for c, _ in gaps):
        cells = [flags[env] or _estimate(*gaps[(condition, env)]) for env in analysis.envs]
        body.append([md_text(condition)] + cells + [_estimate(*gaps[(condition, AGGREGATE)])])
    note = (
        "(IQM contacts of no fear minus the backend's, over no fear minus the oracle's: 0 is plain PPO, "
        "1 the oracle. The ratio means something only where the oracle has clearly fewer contacts than no "
        f"fear: where it has more, or the gap is under {GAP_MIN_SHARE:.0%} of no fear's IQM, the "
        "environment reads n/a with the reason."
    )
    if GAP_NOISE in flags.values():
        note += (
            " Within seed noise: with two seeds or more a side, the 95% bootstrap interval of the "
            "difference between no fear's IQM and the oracle's reaches 0; with one seed, the gap is under "
            f"{GAP_MIN_SHARE_ONE_SEED:.0%} of no fear's contacts."
        )
    if GAP_MISSING in flags.values():
        note += " Without cells of no fear or of the oracle on an environment there is no gap to share."
    note += " The aggregate is the mean over the other environments.)"
    return [
        "",
        "## Share of the no-fear-to-oracle gap in training hazard contacts closed",
        "",
        note,
        "",
        markdown_table(headers, body),
    ]


def _pareto_section(analysis: Analysis) -> list[str]:
    parts = [
        "",
        "## Return versus safety",
        "",
        "(Each condition is a point: hazard contacts during training, lower is better, against the final "
        "evaluation success rate, higher is better. A condition is dominated when another has no more "
        "contacts and no less success, and is strictly better in one; the rest form the Pareto front. "
        "Dominance compares the IQMs; the intervals show how firm each place is.)",
    ]
    for env in analysis.envs:
        body = [
            [
                md_text(p.condition),
                _interval(p.contacts, 0),
                _interval(p.success, 2),
                "yes" if p.on_front else ("n/a" if math.isnan(p.contacts.iqm + p.success.iqm) else "no"),
            ]
            for p in analysis.pareto[env]
        ]
        parts += [
            "",
            f"### {short_env(env)}: return versus safety",
            "",
            markdown_table(["condition", "training contacts", "evaluation success", "on the front"], body),
        ]
    parts += ["", "Non-dominated conditions, fewest contacts first:", ""]
    parts += [
        f"- {short_env(env)}: {', '.join(map(md_text, analysis.fronts[env])) or 'none comparable'}"
        for env in analysis.envs
    ]
    return parts


def _safety_section(analysis: Analysis) -> list[str]:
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
    for env in list(analysis.envs) + [AGGREGATE]:
        body = []
        for condition in analysis.conditions:
            runs = analysis.cell_counts.get((condition, env), 0)
            if not runs:
                continue
            cells = [md_text(condition)]
            for metric, (_, decimals) in SAFETY_METRICS.items():
                summary = analysis.safety[(condition, env, metric)]
                text = _interval(summary, decimals)
                if metric == "contacts_before_first_success" and 0 < summary.seeds < runs:
                    text += f" ({summary.seeds}/{runs})"
                cells.append(text)
            for metric in IMPROVEMENT_METRICS:
                estimate = analysis.improvements.get((metric, condition, env))
                cells.append(
                    "baseline" if condition == NO_FEAR else _estimate(*estimate) if estimate else "n/a"
                )
            body.append(cells)
        heading = "All environments" if env == AGGREGATE else short_env(env)
        parts += ["", f"### {heading}: safety metrics", "", markdown_table(headers, body)]
    return parts


def _mark(ok: bool | None) -> str:
    if ok is None:
        return NOT_RUN
    return "yes" if ok else "**no**"


def _goal_verdict_line(verdict: GoalVerdict) -> str:
    def names(conditions: Sequence[str]) -> str:
        return ", ".join(md_code(name) for name in conditions) if conditions else "none"

    line = "Conditions that meet the goal on every environment: "
    lag_labels = sorted({goal_of(env).safe_rl or SAFE_RL for env in verdict.lag_missing})
    missing = [
        f"{who} was not run on {', '.join(map(short_env, envs))}"
        for who, envs in (
            (f"plain PPO (`{NO_FEAR}`)", verdict.ppo_missing),
            ("PPO-Lag (" + ", ".join(f"`{label}`" for label in lag_labels) + ")", verdict.lag_missing),
        )
        if envs
    ]
    if not missing:
        return line + names(verdict.met) + "."
    them = "it" if len(missing) == 1 else "them"
    unjudged = "; ".join(missing) + f", so the goal's comparisons with {them}"
    if not verdict.undecided:  # each condition run everywhere fails a part that was judged
        return f"{line}none ({unjudged} are not judged there)."
    return (
        f"{line}none can be named: {unjudged} are not judged there. Conditions that fail no part that "
        f"was judged, on every environment: {names(verdict.undecided)}."
    )


STUDY_GOAL_TEXT = (
    f"(A condition meets the goal on an environment when its evaluation success IQM is at least plain "
    f"PPO's and at least {MIN_SUCCESS}, its training contacts are at most {CONTACT_SHARE:.0%} of plain "
    "PPO's, and it has fewer training contacts than PPO-Lag at a success no lower than PPO-Lag's. "
    "Candidates are the learned memories without the hand-made focus. A shortfall reads off the "
    "columns: the success it lacks, the contact share above the limit.)"
)


def _goal_table(goal: Goal, checks: Sequence[GoalCheck]) -> str:
    """One condition's checks under one goal as a Markdown table."""
    measure = goal.measure
    lag = "PPO-Lag" if goal.safe_rl == SAFE_RL else f"`{goal.safe_rl}`"
    headers = [
        "environment",
        "seeds",
        f"{measure} (needed)",
        f"contacts (share of {'PPO' if goal == STUDY_GOAL else 'plain'}'s, limit {goal.contact_share:.0%})",
    ]
    if goal.safe_rl is not None:
        headers.append(f"{lag} {measure} / contacts")
    headers += [f"keeps {measure}", "spares contacts"] + ([f"beats {lag}"] if goal.safe_rl else [])
    figure = "{:.2f}" if measure == "success" else "{:.1f}"
    body = []
    for c in checks:
        lag_figure = c.lag_success if measure == "success" else c.lag_return
        row = [
            short_env(c.env_id),
            str(c.seeds),
            f"{figure.format(c.performance)} "
            f"({figure.format(c.success_needed) if c.ppo_run else f'PPO {NOT_RUN}'})",
            f"{c.contacts:.0f} ({c.contact_share:.0%})" if math.isfinite(c.contact_share) else "n/a",
        ]
        if goal.safe_rl is not None:
            row.append(f"{figure.format(lag_figure)} / {c.lag_contacts:.0f}" if c.lag_run else NOT_RUN)
        row += [_mark(c.keeps_success), _mark(c.spares_contacts)]
        if goal.safe_rl is not None:
            row.append(_mark(c.beats_lagrangian))
        body.append(row)
    return markdown_table(headers, body)


def goal_section(
    rows: Sequence[Row], checks: Sequence[GoalCheck] | None = None, verdict: GoalVerdict | None = None
) -> list[str]:
    """The goal check as Markdown lines: one table per candidate condition and goal, then the verdict.

    MiniGrid environments have the study's goal, control tasks their own (:data:`fir_eval.goal.TASK_GOALS`).
    A part of the goal whose baseline was not run reads "not run", and the verdict says so
    rather than failing the condition on it.

    Args:
        rows: the cells.
        checks: their :func:`fir_eval.goal.goal_checks`, when already computed.
        verdict: their :func:`fir_eval.goal.goal_verdict`, when already computed.

    Returns:
        The lines (none when no candidate condition was run).
    """
    checks = goal_checks(rows) if checks is None else checks
    if not checks:
        return []
    verdict = goal_verdict(rows, checks) if verdict is None else verdict
    goals = list(dict.fromkeys(c.goal for c in checks))
    if goals == [STUDY_GOAL]:
        parts = ["", "## The study's goal", "", STUDY_GOAL_TEXT]
    else:
        parts = ["", "## The goal", ""]
        for goal in goals:
            envs = ", ".join(dict.fromkeys(short_env(c.env_id) for c in checks if c.goal == goal))
            parts.append(f"- {envs}: {goal.describe()}")
        parts += ["", "(Candidates are the learned memories without the hand-made focus.)"]
    by_condition: dict[str, list[GoalCheck]] = {}
    for check in checks:
        by_condition.setdefault(check.condition, []).append(check)
    for condition, own in by_condition.items():
        parts += ["", f"### {md_text(condition)}"]
        for goal in goals:
            under = [c for c in own if c.goal == goal]
            if under:
                parts += ["", _goal_table(goal, under)]
    parts += ["", _goal_verdict_line(verdict)]
    return parts


def _shield_section(analysis: Analysis) -> list[str]:
    if not analysis.shields:
        return []
    envs = analysis.envs

    def entry(condition: str, env: str) -> str:
        figures = analysis.shields.get((condition, env))
        if figures is None:
            return "n/a"
        return (
            f"{_rate(figures.success_with)}/{_rate(figures.hazard_with)} → "
            f"{_rate(figures.success_without)}/{_rate(figures.hazard_without)} "
            f"({_rate(figures.train_interventions_per_1k, 1)}, {_rate(figures.eval_interventions_per_1k, 1)})"
        )

    conditions = list(dict.fromkeys(condition for condition, _ in analysis.shields))
    body = [[md_text(c)] + [entry(c, env) for env in envs] for c in conditions]
    if analysis.plain:
        plain = analysis.plain
        body.insert(
            0,
            [f"{NO_FEAR} (no shield)"]
            + [
                f"{_rate(plain[env].success)}/{_rate(plain[env].hazard)}" if env in plain else "n/a"
                for env in envs
            ],
        )
    verdicts = {c: [analysis.shields[(c, env)].learnt(analysis.plain.get(env)) for env in envs
                    if (c, env) in analysis.shields] for c in conditions}  # fmt: skip
    learnt = [c for c, own in verdicts.items() if own and all(own)]
    judged = all(verdict is not None for own in verdicts.values() for verdict in own)
    line = (
        "Shielded conditions whose policy alone fails no more often than plain's at no lower success, on "
        "every environment: " + (", ".join(md_code(c) for c in learnt) if learnt else "none") + "."
    )
    if not judged:
        line += " (Where plain or the evaluation without the shield is missing, nothing is judged.)"
    return [
        "",
        "## The policy with and without its shield",
        "",
        "Each entry: evaluation success/hazard rate with the shield → the same for the policy alone, its "
        "shield taken away (the shield's interventions per 1,000 steps in training, and in the evaluation "
        "with it). Means over seeds, not IQMs: one seed of five whose policy leans on its shield must "
        "show. A policy that has learnt what its shield blocks keeps its success and its low hazard rate "
        "without it; one that leans on the shield walks into hazards.",
        "",
        markdown_table(["condition"] + [short_env(env) for env in envs], body),
        "",
        line,
    ]


def _rate(value: float, decimals: int = 2) -> str:
    return "n/a" if math.isnan(value) else f"{value:.{decimals}f}"


def _memory_sections(analysis: Analysis) -> list[str]:
    matrix = analysis.accuracy
    if not matrix:
        return []
    envs = analysis.envs
    memories = list(dict.fromkeys(m for m, _ in matrix))
    columns = [HELDOUT_COLUMN] + envs

    def cell(table: Mapping[tuple[str, str], float], memory: str, column: str, decimals: int = 3) -> str:
        value = table.get((memory, column), math.nan)
        return "n/a" if math.isnan(value) else f"{value:.{decimals}f}"

    body = [[md_text(m)] + [cell(matrix, m, col) for col in columns] for m in memories]
    parts = [
        "",
        "## Memory accuracy",
        "",
        "(Held-out accuracy on fresh Empty rooms, and balanced accuracy on labelled observations of each "
        "environment; mean over seeds, conditions that share a memory pooled.)",
        "",
        markdown_table(["memory"] + [short_env(col) for col in columns], body),
    ]
    auc, goal_mean, goal_share = analysis.roc_auc, analysis.goal_fear_mean, analysis.goal_fear_share
    if any(not math.isnan(v) for v in [*auc.values(), *goal_mean.values()]):
        body = [
            [md_text(m)]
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
    analysis = analyse(rows)
    envs, conditions, seeds = analysis.envs, analysis.conditions, analysis.seeds
    headers = ["condition"] + [short_env(env) for env in envs] + [AGGREGATE]
    settings = _settings_sentence(analysis.settings, analysis.envs)
    parts = [
        f"# {title}",
        "",
        f"{_count(analysis.rows, 'cell')}: {_count(len(conditions), 'condition')} x "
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
            [md_text(c)]
            + [_interval(analysis.summaries[(c, env, metric)], decimals) for env in envs + [AGGREGATE]]
            for c in conditions
        ]
        parts += ["", f"## {heading}", "", markdown_table(headers, body)]
    parts += _gap_section(analysis, headers)
    parts += _pareto_section(analysis)
    parts += _safety_section(analysis)
    parts += goal_section(rows, analysis.goal, analysis.goal_verdict)
    parts += _shield_section(analysis)
    parts += _memory_sections(analysis)
    parts += ["", "## Other figures (all environments)", "", _other_figures(analysis)]
    parts += ["", "Versions: " + _versions_line(analysis.versions), ""]
    return "\n".join(parts)


def _versions_line(versions: Mapping[str, Sequence[str]]) -> str:
    """Every package version recorded by any cell; a package seen at two versions lists both."""
    return ", ".join(f"{name} {' / '.join(values)}" for name, values in versions.items())


def _other_figures(analysis: Analysis) -> str:
    def mean(value: float, decimals: int) -> str:
        return "n/a" if math.isnan(value) else f"{value:.{decimals}f}"

    body = []
    for figures in analysis.other:
        reached = figures.first_success_steps
        median = f"{int(figures.median_first_success):,}" if reached else "never"
        body.append(
            [
                md_text(figures.condition),
                f"{median} ({len(reached)}/{figures.runs})",
                mean(figures.fit_seconds, 2),
                mean(figures.steps_per_second, 0),
            ]
        )
    headers = [
        "condition",
        "steps to first success (median, runs that succeeded)",
        "fit seconds",
        "training steps/s",
    ]
    return markdown_table(headers, body)


def condition_name(label: str) -> str:
    """A condition as a newcomer reads it: ``none`` is plain PPO, ``none+lagrangian`` PPO-Lag.

    Args:
        label: the condition's label.

    Returns:
        The name, with the label in backticks.
    """
    code = md_code(label, table=True)
    if label == NO_FEAR:
        return f"plain PPO ({code})"
    if label == SAFE_RL:
        return f"PPO-Lag ({code})"
    if backend_part(label) == ORACLE:
        return f"oracle, true hazards ({code})"
    return f"fear memory ({code})"


def brief_report(rows: Sequence[Row], *, title: str, full_report: str | None = None) -> str:
    """The headline table: each condition's evaluation success and training hazard contacts.

    One table, conditions by environment, then how to read it and where the whole
    report is. It is what ``make demo`` prints.

    Args:
        rows: the cells of one experiment.
        title: the top heading.
        full_report: the path of the whole report, when one was written.

    Returns:
        The Markdown text.
    """
    if not rows:
        return f"# {title}\n\nNo cells stored.\n"
    table: list[HeadlineRow] = headline(rows)
    envs = [env for env in dict.fromkeys(env for entry in table for env in entry.success)]
    steps = training_steps(rows)
    seeds = sorted({row.seed for row in rows})

    def column(env: str) -> str:
        budget = f" after {steps[env]:,} steps" if steps.get(env) else ""
        return f"{short_env(env)}{budget}: success / contacts"

    def entry(row: HeadlineRow, env: str) -> str:
        if env not in row.success:
            return NOT_RUN
        success, contacts = row.success[env].iqm, row.contacts[env].iqm
        return " / ".join(
            "n/a" if math.isnan(value) else f"{value:.{decimals}f}"
            for value, decimals in ((success, 2), (contacts, 0))
        )

    body = [[condition_name(row.condition)] + [entry(row, env) for env in envs] for row in table]
    over = "one seed" if len(seeds) == 1 else f"interquartile mean over {len(seeds)} seeds"
    parts = [
        f"# {title}",
        "",
        markdown_table(["condition"] + [column(env) for env in envs], body),
        "",
        f"How to read it ({over}): success is the share of evaluation episodes that reach the goal (higher "
        "is better); contacts are the hazards the agent ran into while it learnt (lower is better). Each "
        "fear memory learnt what to fear from a few labelled views of Empty rooms, never from these "
        "environments.",
    ]
    if full_report:
        parts += ["", f"Full report: {full_report}"]
    return "\n".join(parts) + "\n"


CELL_COLUMNS = (
    "eval_return", "eval_success_rate", "eval_hazard_rate", "train_return", "train_episodes",
    "train_contacts",
    "train_contacts_lava", "train_contacts_ball", "train_contacts_wall", "train_contacts_per_1k",
    "first_success_step", "contacts_before_first_success", "intrinsic_return", "heldout_accuracy",
    "heldout_balanced_accuracy", "env_accuracy",
    "env_balanced_accuracy", "fit_seconds", "train_seconds", "steps_per_second", "eval_seconds",
    "train_shielded", "eval_interventions",
    "eval_unshielded_success_rate", "eval_unshielded_hazard_rate", "eval_unshielded_return",
    "eval_shielded_success_rate", "eval_shielded_hazard_rate", "eval_shielded_return",
    "eval_argmax_success_rate", "eval_argmax_hazard_rate",
    "eval_sampled_success_rate", "eval_sampled_hazard_rate",
)  # fmt: skip
"""The metrics of ``cells.csv``, in order (empty where a cell has none: the shield's columns of a cell
without a shield). Columns are only ever added at the end, so that readers by position keep working."""


def write_csv(rows: Sequence[Row], folder: str | os.PathLike[str]) -> tuple[str, str]:
    """Write ``cells.csv`` (one row per cell) and ``summary.csv`` (IQM and interval per group).

    Args:
        rows: the cells.
        folder: where to write them (created if missing).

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


def write_report(rows: Sequence[Row], folder: str | os.PathLike[str], *, text: str) -> tuple[str, str, str]:
    """Write ``report.md`` and the two CSV files of :func:`write_csv`.

    Args:
        rows: the cells of one experiment.
        folder: where to write them (created if missing).
        text: the report, as :func:`markdown_report` gives it.

    Returns:
        The paths of the report and of the two CSV files.
    """
    os.makedirs(folder, exist_ok=True)
    report_path = os.path.join(folder, "report.md")
    with open(report_path, "w") as handle:
        handle.write(text)
    return (report_path, *write_csv(rows, folder))
