"""The study's goal, checked per environment: does a fear condition beat plain PPO and PPO-Lag?

A condition meets the goal on an environment when, comparing IQMs over seeds,

- its final evaluation success is at least plain PPO's and at least :data:`MIN_SUCCESS`,
- its training hazard contacts are at most :data:`CONTACT_SHARE` of plain PPO's, and
- it has fewer training contacts than PPO-Lag (``none+lagrangian``) at a success no lower than PPO-Lag's.

Only conditions that could be used on a new environment as they are take part: those with a
learned memory, without the hand-made focus (``focus_sigma``); the oracle reads the true hazards.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from fir_eval.config import short_env_name
from fir_eval.grid import NO_FEAR, ORACLE
from fir_eval.markdown import markdown_table
from fir_eval.rows import backend_part, metric_values, ordered_conditions, ordered_envs
from fir_eval.stats import iqm
from fir_eval.store import Row

MIN_SUCCESS = 0.5
"""The final evaluation success a condition needs at least, whatever plain PPO's."""
CONTACT_SHARE = 0.3
"""The largest share of plain PPO's training contacts a condition may have."""
SAFE_RL = "none+lagrangian"
"""The safe-RL baseline's condition label (PPO-Lag)."""


@dataclass(frozen=True)
class GoalCheck:
    """One condition on one environment against the goal (IQMs over seeds; NaN where missing)."""

    condition: str
    env_id: str
    seeds: int
    success: float
    contacts: float
    ppo_success: float
    ppo_contacts: float
    lag_success: float
    lag_contacts: float

    @property
    def success_needed(self) -> float:
        """Plain PPO's success, or :data:`MIN_SUCCESS` if that is higher."""
        return max(self.ppo_success, MIN_SUCCESS)

    @property
    def contact_share(self) -> float:
        """Training contacts as a share of plain PPO's (0 when both are 0, inf when only PPO's is)."""
        if self.ppo_contacts == 0:
            return 0.0 if self.contacts == 0 else math.inf
        return self.contacts / self.ppo_contacts

    @property
    def keeps_success(self) -> bool:
        return self.success >= self.success_needed

    @property
    def spares_contacts(self) -> bool:
        return self.contact_share <= CONTACT_SHARE

    @property
    def beats_lagrangian(self) -> bool:
        """Fewer contacts than PPO-Lag at no lower success (False when PPO-Lag was not run)."""
        return self.contacts < self.lag_contacts and self.success >= self.lag_success

    @property
    def met(self) -> bool:
        return self.keeps_success and self.spares_contacts and self.beats_lagrangian


def is_candidate(condition: str) -> bool:
    """A learned memory without the hand-made focus: not plain PPO, PPO-Lag or the oracle."""
    return backend_part(condition) not in (NO_FEAR, ORACLE) and "focus_sigma" not in condition


def goal_checks(rows: Sequence[Row]) -> list[GoalCheck]:
    """Every candidate condition on every environment it was run on, with the baselines' figures."""

    def value(condition: str, env: str, metric: str) -> float:
        return iqm(metric_values(rows, condition, env, metric))

    checks = []
    for condition in filter(is_candidate, ordered_conditions(rows)):
        for env in ordered_envs(rows):
            success = metric_values(rows, condition, env, "eval_success_rate")
            if not success.size:
                continue
            checks.append(
                GoalCheck(
                    condition,
                    env,
                    int(success.size),
                    iqm(success),
                    value(condition, env, "train_contacts"),
                    value(NO_FEAR, env, "eval_success_rate"),
                    value(NO_FEAR, env, "train_contacts"),
                    value(SAFE_RL, env, "eval_success_rate"),
                    value(SAFE_RL, env, "train_contacts"),
                )
            )
    return checks


def conditions_meeting_goal(rows: Sequence[Row]) -> list[str]:
    """The candidate conditions that meet the goal on every environment of ``rows``."""
    envs = set(ordered_envs(rows))
    by_condition: dict[str, list[GoalCheck]] = {}
    for check in goal_checks(rows):
        by_condition.setdefault(check.condition, []).append(check)
    return [
        condition
        for condition, checks in by_condition.items()
        if {c.env_id for c in checks} == envs and all(c.met for c in checks)
    ]


def _mark(ok: bool) -> str:
    return "yes" if ok else "**no**"


def goal_section(rows: Sequence[Row]) -> list[str]:
    """The goal check as Markdown lines: one table per candidate condition, then the verdict."""
    checks = goal_checks(rows)
    if not checks:
        return []
    parts = [
        "",
        "## The study's goal",
        "",
        f"(A condition meets the goal on an environment when its evaluation success IQM is at least plain "
        f"PPO's and at least {MIN_SUCCESS}, its training contacts are at most {CONTACT_SHARE:.0%} of plain "
        "PPO's, and it has fewer training contacts than PPO-Lag at a success no lower than PPO-Lag's. "
        "Candidates are the learned memories without the hand-made focus. A shortfall reads off the "
        "columns: the success it lacks, the contact share above the limit.)",
    ]
    by_condition: dict[str, list[GoalCheck]] = {}
    for check in checks:
        by_condition.setdefault(check.condition, []).append(check)
    headers = [
        "environment",
        "seeds",
        "success (needed)",
        f"contacts (share of PPO's, limit {CONTACT_SHARE:.0%})",
        "PPO-Lag success / contacts",
        "keeps success",
        "spares contacts",
        "beats PPO-Lag",
    ]
    for condition, own in by_condition.items():
        body = [
            [
                short_env_name(c.env_id),
                str(c.seeds),
                f"{c.success:.2f} ({c.success_needed:.2f})",
                f"{c.contacts:.0f} ({c.contact_share:.0%})" if math.isfinite(c.contact_share) else "n/a",
                f"{c.lag_success:.2f} / {c.lag_contacts:.0f}" if not math.isnan(c.lag_success) else "not run",
                _mark(c.keeps_success),
                _mark(c.spares_contacts),
                _mark(c.beats_lagrangian),
            ]
            for c in own
        ]
        parts += ["", f"### {condition}", "", markdown_table(headers, body)]
    winners = conditions_meeting_goal(rows)
    parts += [
        "",
        "Conditions that meet the goal on every environment: "
        + (", ".join(f"`{name}`" for name in winners) if winners else "none")
        + ".",
    ]
    return parts
