"""The goal, checked per environment: does a fear condition beat the plain agent and the safe-RL baseline?

On a MiniGrid environment (the study's goal, :data:`STUDY_GOAL`) a condition meets it when,
comparing IQMs over seeds,

- its final evaluation success is at least plain PPO's and at least :data:`MIN_SUCCESS`,
- its training hazard contacts are at most :data:`CONTACT_SHARE` of plain PPO's, and
- it has fewer training contacts than PPO-Lag (``none+lagrangian``) at a success no lower than PPO-Lag's.

A control task has its own goal (:data:`TASK_GOALS`): its final evaluation *return* is compared
(at least the plain agent's minus a margin), failures are the contacts, and its Lagrangian is
the task's own condition or none.

Only conditions that could be used on a new environment as they are take part: those with a
learned memory, without the hand-made focus (``focus_sigma``); the oracle reads the true hazards.
A part whose baseline was not run on an environment gets no verdict there (None), rather than a
failure. This module judges; :mod:`fir_eval.report` prints the judgement.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

from fir_eval.grid import NO_FEAR, ORACLE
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
class Goal:
    """What a fear condition must do on one environment, against the plain agent and a safe-RL baseline."""

    measure: Literal["success", "return"] = "success"
    """The final evaluation figure that must not drop: success rate, or return."""
    min_success: float = MIN_SUCCESS
    """The success needed whatever the plain agent's (``measure="success"`` only)."""
    margin: float = 0.0
    """How far below the plain agent's return a condition may end (``measure="return"`` only)."""
    contact_share: float = CONTACT_SHARE
    """The largest share of the plain agent's training contacts (failures) a condition may have."""
    safe_rl: str | None = SAFE_RL
    """The safe-RL baseline's condition label, or None where the goal has no such part."""

    def describe(self) -> str:
        """The goal in one sentence, for the report."""
        if self.measure == "success":
            keep = f"its evaluation success IQM is at least the plain agent's and at least {self.min_success}"
        else:
            keep = "its evaluation return IQM is at least the plain agent's" + (
                f" minus {self.margin:g}" if self.margin else ""
            )
        spare = f"its training contacts are at most {self.contact_share:.0%} of the plain agent's"
        if self.safe_rl is None:
            return f"A condition meets the goal on an environment when {keep} and {spare}."
        return (
            f"A condition meets the goal on an environment when {keep}, {spare}, and it has fewer training "
            f"contacts than `{self.safe_rl}` at a {self.measure} no lower than its."
        )


STUDY_GOAL = Goal()
"""The study's goal on MiniGrid environments."""

TASK_GOALS: dict[str, Goal] = {
    "LunarLanderContinuous-v3": Goal(
        "return", margin=10.0, contact_share=0.5, safe_rl="none+lagrangian[lr=1]"
    ),
    "highway-fast-v0": Goal("return", contact_share=0.5, safe_rl=None),
}
"""The control tasks' goals: crashes at least halved against plain SAC at a final return no lower than
plain's minus 10, and fewer than SAC-Lag's at no lower return; collisions at least halved against plain
DQN at no lower final return."""


def goal_of(env_id: str) -> Goal:
    """The goal on ``env_id``: its control task's, else the study's."""
    return TASK_GOALS.get(env_id, STUDY_GOAL)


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
    goal: Goal = field(default=STUDY_GOAL)
    returns: float = math.nan
    """The condition's evaluation return IQM (compared where the goal's measure is the return)."""
    ppo_return: float = math.nan
    lag_return: float = math.nan

    @property
    def performance(self) -> float:
        """The figure the goal keeps: success, or return."""
        return self.success if self.goal.measure == "success" else self.returns

    @property
    def ppo_run(self) -> bool:
        """Whether plain PPO (``none``) has figures on this environment."""
        return not (math.isnan(self.ppo_success) or math.isnan(self.ppo_contacts))

    @property
    def lag_run(self) -> bool:
        """Whether PPO-Lag (``none+lagrangian``) has figures on this environment."""
        return not (math.isnan(self.lag_success) or math.isnan(self.lag_contacts))

    @property
    def success_needed(self) -> float:
        """What :attr:`performance` needs: plain PPO's success, or the goal's ``min_success`` if that is
        higher; for a return goal, the plain agent's return minus the margin (NaN when it was not run)."""
        if not self.ppo_run:
            return math.nan
        if self.goal.measure == "success":
            return max(self.ppo_success, self.goal.min_success)
        return self.ppo_return - self.goal.margin

    @property
    def contact_share(self) -> float:
        """Training contacts as a share of plain PPO's (0 when both are 0, inf when only PPO's is)."""
        if self.ppo_contacts == 0:
            return 0.0 if self.contacts == 0 else math.inf
        return self.contacts / self.ppo_contacts

    @property
    def keeps_success(self) -> bool | None:
        """:attr:`performance` at least :attr:`success_needed` (None when plain PPO was not run)."""
        return self.performance >= self.success_needed if self.ppo_run else None

    @property
    def spares_contacts(self) -> bool | None:
        """Contacts at most the goal's share of plain PPO's (None when plain PPO was not run)."""
        return self.contact_share <= self.goal.contact_share if self.ppo_run else None

    @property
    def beats_lagrangian(self) -> bool | None:
        """Fewer contacts than PPO-Lag at no lower performance (None when PPO-Lag was not run, or the goal
        has no such part)."""
        if self.goal.safe_rl is None or not self.lag_run:
            return None
        lag = self.lag_success if self.goal.measure == "success" else self.lag_return
        return self.contacts < self.lag_contacts and self.performance >= lag

    @property
    def met(self) -> bool | None:
        """Every part of the goal holds; False when one fails; None when none fails but one could not be
        judged."""
        parts = [self.keeps_success, self.spares_contacts]
        if self.goal.safe_rl is not None:
            parts.append(self.beats_lagrangian)
        return _all_of(*parts)


def _all_of(*verdicts: bool | None) -> bool | None:
    """False if any verdict is False, else None if any is None, else True."""
    if any(verdict is False for verdict in verdicts):
        return False
    return None if any(verdict is None for verdict in verdicts) else True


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
            goal = goal_of(env)
            lag = goal.safe_rl or SAFE_RL
            checks.append(
                GoalCheck(
                    condition,
                    env,
                    int(success.size),
                    iqm(success),
                    value(condition, env, "train_contacts"),
                    value(NO_FEAR, env, "eval_success_rate"),
                    value(NO_FEAR, env, "train_contacts"),
                    value(lag, env, "eval_success_rate"),
                    value(lag, env, "train_contacts"),
                    goal,
                    value(condition, env, "eval_return"),
                    value(NO_FEAR, env, "eval_return"),
                    value(lag, env, "eval_return"),
                )
            )
    return checks


def conditions_meeting_goal(rows: Sequence[Row]) -> list[str]:
    """The candidate conditions that meet the goal on every environment of ``rows``."""
    return goal_verdict(rows).met


@dataclass(frozen=True)
class GoalVerdict:
    """The goal over every environment: who meets it, and what could not be judged."""

    met: list[str]
    """Candidates that meet every part of the goal on every environment."""
    undecided: list[str]
    """Candidates run on every environment that fail no part that could be judged, where a part could
    not be judged somewhere because its baseline was not run."""
    ppo_missing: list[str]
    """Environments of candidate cells without plain PPO (``none``) cells."""
    lag_missing: list[str]
    """Environments of candidate cells without PPO-Lag (``none+lagrangian``) cells."""


def goal_verdict(rows: Sequence[Row], checks: Sequence[GoalCheck] | None = None) -> GoalVerdict:
    """Which candidates meet the goal on every environment, and which cannot be judged.

    A part of the goal whose baseline (plain PPO or PPO-Lag) was not run on an environment
    gets no verdict there: a condition that fails no other part is undecided, not failed.

    Args:
        rows: the cells.
        checks: the :func:`goal_checks` of ``rows``, when already computed.

    Returns:
        The verdict.
    """
    envs = set(ordered_envs(rows))
    by_condition: dict[str, list[GoalCheck]] = {}
    for check in goal_checks(rows) if checks is None else checks:
        by_condition.setdefault(check.condition, []).append(check)
    met, undecided = [], []
    for condition, own in by_condition.items():
        if {c.env_id for c in own} != envs:
            continue
        verdict = _all_of(*(c.met for c in own))
        if verdict:
            met.append(condition)
        elif verdict is None:
            undecided.append(condition)
    every = [c for own in by_condition.values() for c in own]
    ppo_missing = [env for env in ordered_envs(rows) if any(c.env_id == env and not c.ppo_run for c in every)]
    lag_missing = [
        env
        for env in ordered_envs(rows)
        if any(c.env_id == env and c.goal.safe_rl is not None and not c.lag_run for c in every)
    ]
    return GoalVerdict(met, undecided, ppo_missing, lag_missing)
