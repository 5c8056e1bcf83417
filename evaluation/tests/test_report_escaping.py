"""Condition labels cannot inject Markdown into a report (issue 28, item 6): newlines, ``#``, ``|``, HTML,
links and emphasis in a label are rendered as the text they are; ordinary labels are unchanged."""

from __future__ import annotations

import re

import pytest

from fir_eval.markdown import md_code, md_text
from fir_eval.report import brief_report, condition_name, markdown_report

from ._rows import LAVA, SHIFT, make_row

HOSTILE = "knn[note=a\n# Owned | x <script>alert(1)</script> [link](http://e.test) `tick` _em_ *b* &amp;]"


def rows(label: str = HOSTILE):
    made = []
    for condition in ("none", "oracle", label):
        for env in (LAVA, SHIFT):
            for seed in range(3):
                metrics = {"eval_return": 0.1 * seed, "eval_success_rate": 0.5, "train_contacts": 10 + seed,
                           "heldout_accuracy": 0.9, "env_balanced_accuracy": 0.7}  # fmt: skip
                made.append(make_row(condition, env, seed, metrics))
    return made


def unescaped_pipes(line: str) -> int:
    return len(re.findall(r"(?<!\\)\|", line))


@pytest.mark.parametrize(
    "label",
    ["knn", "none+lagrangian", "knn[focus_sigma=1.0]", "oracle+shield[cost=0.01,fade=0:50000]",
     "knn+reward[price=0.2,in=0:20000]+experience[phobia=false]",
     "hopfield+shield[end=true,trial=0.1]+experience"],
)  # fmt: skip
def test_ordinary_labels_pass_unchanged(label):
    assert md_text(label) == label
    assert md_code(label) == f"`{label}`" == md_code(label, table=True)


def test_markup_is_escaped_and_controls_are_made_visible():
    assert md_text("a\nb") == "a\\nb" and md_text("a\r\u2028b") == "a\\r\\u2028b"
    assert md_text("# x | <b>") == "\\# x \\| \\<b\\>"
    assert md_text("[t](http://e)") == "[t]\\(http://e\\)"
    assert md_text("_em_ a_b *s*") == "\\_em\\_ a_b \\*s\\*"
    assert md_code("a`b") == "``a`b``" and md_code("`a") == "`` `a ``"
    assert md_code("a|b", table=True) == "`a\\|b`" and md_code("a\nb") == "`a\\nb`"


def test_a_hostile_label_stays_in_its_cell_and_on_its_line():
    text = markdown_report(rows(), title="t")
    assert md_text(HOSTILE) in text
    assert "<script>" not in text and "](http" not in text and "`tick`" not in text
    assert not any(line.startswith("# Owned") for line in text.splitlines())
    lines = text.splitlines()
    for index, line in enumerate(lines):
        if line.startswith("| ---"):  # a table's rule: every row below has as many cells as its header
            width = unescaped_pipes(lines[index - 1])
            for row in lines[index + 1 :]:
                if not row.startswith("|"):
                    break
                assert unescaped_pipes(row) == width, row
    headings = [line for line in lines if line.startswith("#")]
    assert all(
        HOSTILE.split("\n")[1] not in heading for heading in headings if not heading.startswith("### ")
    )


def test_the_brief_report_shows_a_hostile_label_as_one_code_span():
    text = brief_report(rows(), title="t")
    table = [line for line in text.splitlines() if line.startswith("| fear memory")]
    assert len(table) == 1 and unescaped_pipes(table[0]) == unescaped_pipes(text.splitlines()[2])
    assert condition_name(HOSTILE) in table[0]
    assert "\n# Owned" not in text


def test_ordinary_labels_render_as_before():
    text = markdown_report(rows("knn[focus_sigma=1.0]"), title="t")
    assert "| knn[focus_sigma=1.0] |" in text
    assert "fear memory (`knn[focus_sigma=1.0]`)" in brief_report(rows("knn[focus_sigma=1.0]"), title="t")
