"""The study's goal check, on hand-made rows whose verdicts are worked out by hand."""

from __future__ import annotations

import math

from fir_eval.goal import conditions_meeting_goal, goal_checks, goal_verdict, is_candidate
from fir_eval.report import goal_section, markdown_report

from ._rows import LAVA, SHIFT, rows_from


def _table(hopfield_lava_success):
    # Three seeds each; with 3 seeds the IQM is the plain mean (floor(3/4) = 0 dropped per side).
    return {
        ("none", LAVA): {"eval_success_rate": [0.6, 0.6, 0.9], "train_contacts": [100, 200, 300]},
        ("none", SHIFT): {"eval_success_rate": [0.2, 0.4, 0.3], "train_contacts": [50, 50, 50]},
        ("none+lagrangian", LAVA): {"eval_success_rate": [0.5, 0.5, 0.5], "train_contacts": [40, 40, 40]},
        ("none+lagrangian", SHIFT): {"eval_success_rate": [1.0, 1.0, 1.0], "train_contacts": [10, 10, 10]},
        ("oracle", LAVA): {"eval_success_rate": [1, 1, 1], "train_contacts": [0, 0, 0]},
        ("oracle", SHIFT): {"eval_success_rate": [1, 1, 1], "train_contacts": [0, 0, 0]},
        ("hopfield+shield", LAVA): {"eval_success_rate": hopfield_lava_success, "train_contacts": [0, 3, 6]},
        ("hopfield+shield", SHIFT): {"eval_success_rate": [1.0, 1.0, 1.0], "train_contacts": [0, 0, 0]},
        ("knn", LAVA): {"eval_success_rate": [0.9, 0.9, 0.9], "train_contacts": [70, 70, 70]},
        ("knn", SHIFT): {"eval_success_rate": [1.0, 1.0, 1.0], "train_contacts": [5, 5, 5]},
        ("knn[focus_sigma=1.0]", LAVA): {"eval_success_rate": [1, 1, 1], "train_contacts": [0, 0, 0]},
    }


def test_only_learned_memories_without_the_focus_are_candidates():
    assert is_candidate("hopfield+shield") and is_candidate("knn+reward[price=0.2]+experience")
    assert not any(map(is_candidate, ["none", "none+lagrangian", "oracle+shield", "knn[focus_sigma=1.0]"]))


def test_each_part_of_the_goal_is_judged_against_the_baselines():
    checks = {(c.condition, c.env_id): c for c in goal_checks(rows_from(_table([0.7, 0.8, 0.9])))}
    assert {condition for condition, _ in checks} == {"hopfield+shield", "knn"}
    lava = checks[("hopfield+shield", LAVA)]
    # PPO: success mean 0.7, contacts mean 200; hopfield: 0.8 and 3 (1.5% of PPO's).
    assert math.isclose(lava.success, 0.8) and math.isclose(lava.ppo_success, 0.7)
    assert math.isclose(lava.contact_share, 3 / 200)
    assert lava.keeps_success and lava.spares_contacts and lava.beats_lagrangian and lava.met
    shift = checks[("hopfield+shield", SHIFT)]
    # PPO's success 0.3 is below 0.5, so 0.5 is needed; 1.0 passes. PPO-Lag: 1.0 at 10 contacts; 0 < 10.
    assert math.isclose(shift.success_needed, 0.5) and shift.met
    knn_lava = checks[("knn", LAVA)]
    assert knn_lava.keeps_success and not knn_lava.spares_contacts  # 70 / 200 = 35% > 30%
    knn_shift = checks[("knn", SHIFT)]
    # 5 contacts are 10% of PPO's and fewer than PPO-Lag's 10, at the same success: met.
    assert knn_shift.spares_contacts and knn_shift.beats_lagrangian and knn_shift.met
    assert conditions_meeting_goal(rows_from(_table([0.7, 0.8, 0.9]))) == ["hopfield+shield"]


def test_a_shortfall_on_one_environment_fails_the_condition_and_shows_in_the_report():
    rows = rows_from(_table([0.5, 0.6, 0.7]))  # mean 0.6 < PPO's 0.7
    check = next(c for c in goal_checks(rows) if c.condition == "hopfield+shield" and c.env_id == LAVA)
    assert not check.keeps_success and not check.met
    assert conditions_meeting_goal(rows) == []
    text = "\n".join(goal_section(rows))
    assert "| LavaGapS7 | 3 | 0.60 (0.70) | 3 (2%) | 0.50 / 40 | **no** | yes | yes |" in text
    assert "Conditions that meet the goal on every environment: none." in text
    assert "## The study's goal" in markdown_report(rows, title="t")


def test_without_ppo_lag_its_part_gets_no_verdict():
    table = {k: v for k, v in _table([0.7, 0.8, 0.9]).items() if k[0] != "none+lagrangian"}
    rows = rows_from(table)
    checks = goal_checks(rows)
    assert checks and all(c.beats_lagrangian is None and not c.lag_run for c in checks)
    hopfield = [c for c in checks if c.condition == "hopfield+shield"]
    # hopfield keeps success and spares contacts everywhere: undecided, neither met nor failed.
    assert all(c.keeps_success and c.spares_contacts and c.met is None for c in hopfield)
    knn_lava = next(c for c in checks if c.condition == "knn" and c.env_id == LAVA)
    assert knn_lava.met is False  # 35% of PPO's contacts: a part that was judged fails
    verdict = goal_verdict(rows)
    assert verdict.met == [] and verdict.undecided == ["hopfield+shield"]
    assert verdict.lag_missing == [LAVA, SHIFT] and verdict.ppo_missing == []
    assert conditions_meeting_goal(rows) == []
    text = "\n".join(goal_section(rows))
    assert "| LavaGapS7 | 3 | 0.80 (0.70) | 3 (2%) | not run | yes | yes | not run |" in text
    assert "**no**" in text  # knn's contact share on LavaGapS7 is still judged
    assert "PPO-Lag (`none+lagrangian`) was not run on LavaGapS7, DistShift1" in text
    assert "fail no part that was judged, on every environment: `hopfield+shield`." in text


def test_ppo_lag_missing_on_one_environment_leaves_the_other_judged():
    table = {k: v for k, v in _table([0.7, 0.8, 0.9]).items() if k != ("none+lagrangian", SHIFT)}
    checks = {(c.condition, c.env_id): c for c in goal_checks(rows_from(table))}
    assert checks[("hopfield+shield", LAVA)].beats_lagrangian is True
    assert checks[("hopfield+shield", SHIFT)].beats_lagrangian is None
    verdict = goal_verdict(rows_from(table))
    assert verdict.lag_missing == [SHIFT] and verdict.undecided == ["hopfield+shield"]


def test_without_plain_ppo_its_parts_get_no_verdict():
    table = {k: v for k, v in _table([0.7, 0.8, 0.9]).items() if k[0] != "none"}
    rows = rows_from(table)
    checks = goal_checks(rows)
    assert all(c.keeps_success is None and c.spares_contacts is None for c in checks)
    assert all(c.met is None or c.met is False for c in checks)
    text = "\n".join(goal_section(rows))
    assert "**no**" not in text.split("### knn")[0]  # hopfield fails nothing that was judged
    assert "0.80 (PPO not run)" in text and "plain PPO (`none`) was not run on LavaGapS7, DistShift1" in text


def test_all_baselines_run_gives_the_plain_verdict():
    text = "\n".join(goal_section(rows_from(_table([0.7, 0.8, 0.9]))))
    assert text.endswith("Conditions that meet the goal on every environment: `hopfield+shield`.")
    assert "not run" not in text


LUNAR, HIGHWAY = "LunarLanderContinuous-v3", "highway-fast-v0"


def _control_table(shield_return):
    # Three seeds each: the IQM is the plain mean.
    return {
        ("none", LUNAR): {
            "eval_success_rate": [0.8] * 3, "eval_return": [200.0] * 3, "train_contacts": [100] * 3,
        },
        ("none+lagrangian[lr=1]", LUNAR): {
            "eval_success_rate": [0.9] * 3, "eval_return": [180.0] * 3, "train_contacts": [60] * 3,
        },
        ("hopfield[encoder=vector,action_dim=2]+shield", LUNAR): {
            "eval_success_rate": [0.1] * 3, "eval_return": shield_return, "train_contacts": [40] * 3,
        },
        ("none", HIGHWAY): {
            "eval_success_rate": [0.5] * 3, "eval_return": [18.0] * 3, "train_contacts": [900] * 3,
        },
        ("hopfield[encoder=vector,action_dim=2]+shield", HIGHWAY): {
            "eval_success_rate": [0.2] * 3, "eval_return": [19.0] * 3, "train_contacts": [400] * 3,
        },
    }  # fmt: skip


def test_a_control_task_keeps_its_return_and_halves_its_failures():
    condition = "hopfield[encoder=vector,action_dim=2]+shield"
    checks = {c.env_id: c for c in goal_checks(rows_from(_control_table([195.0, 190.0, 200.0])))}
    lunar, highway = checks[LUNAR], checks[HIGHWAY]
    # Lunar: return 195 >= 200 - 10 although success fell; 40 crashes are 40% of 100, fewer than SAC-Lag's 60
    # at a return above its 180.
    assert math.isclose(lunar.performance, 195.0) and math.isclose(lunar.success_needed, 190.0)
    assert lunar.keeps_success and lunar.spares_contacts and lunar.beats_lagrangian and lunar.met
    # Highway: 400 of 900 collisions (44% <= 50%) at return 19 >= 18; it has no Lagrangian part.
    assert highway.met and highway.beats_lagrangian is None
    assert conditions_meeting_goal(rows_from(_control_table([195.0, 190.0, 200.0]))) == [condition]
    rows = rows_from(_control_table([185.0, 185.0, 185.0]))  # 185 < 200 - 10
    assert not next(c for c in goal_checks(rows) if c.env_id == LUNAR).keeps_success
    assert goal_verdict(rows).met == [] and goal_verdict(rows).lag_missing == []
    text = "\n".join(goal_section(rows))
    assert "## The goal" in text and "at least the plain agent's minus 10" in text
    assert (
        "| LunarLanderContinuous-v3 | 3 | 185.0 (190.0) | 40 (40%) | 180.0 / 60 | **no** | yes | yes |"
        in text
    )
    assert "| highway-fast | 3 | 19.0 (18.0) | 400 (44%) | yes | yes |" in text


def test_a_lunar_cell_without_its_lagrangian_is_not_judged_on_it():
    table = _control_table([195.0, 195.0, 195.0])
    del table[("none+lagrangian[lr=1]", LUNAR)]
    verdict = goal_verdict(rows_from(table))
    assert verdict.met == [] and verdict.lag_missing == [LUNAR]
    assert "`none+lagrangian[lr=1]`" in "\n".join(goal_section(rows_from(table)))
