"""The class overview of a gradebook: per root cause, how many students have it and who."""

from __future__ import annotations

import csv
import io

from compare.batch.gradebook import (
    CAUSE_COLUMNS,
    class_overview,
    gradebook_markdown,
    to_csv,
    with_cause_ids,
)

JAC = "nonlinear.compute_meas_obs_jacobian: the range row (nonlinear.py:61): scaled by r"


def _row(ident: str, *causes: str, verdict: str = "fail") -> dict:
    return {
        "id": ident,
        "name": "",
        "verdict": verdict,
        "passed": 1,
        "failed": len(causes),
        "skipped": 0,
        "failing_functions": [c.split(": ")[0] for c in causes],
        "root_causes": list(causes),
        "card": f"cards/{ident}/report.md",
    }


ROWS = [
    _row("ann", JAC, "linear.create_linear_system: sign flip (3 blocks)"),
    # The same mistake at another line of another student's file: one entry.
    _row("bob", JAC.replace("61", "74")),
    _row("cy", "linear.create_linear_system: sign flip (5 blocks)"),
    _row("dee", JAC),
    _row("eve", verdict="pass"),
]


def test_each_root_cause_counts_its_students_most_common_first():
    overview = class_overview(ROWS)
    assert [(c["cause"], c["function"], c["students"], c["ids"]) for c in overview] == [
        ("C1", "nonlinear.compute_meas_obs_jacobian", 3, ["ann", "bob", "dee"]),
        ("C2", "linear.create_linear_system", 2, ["ann", "cy"]),
    ]
    assert overview[0]["mistake"] == "the range row (nonlinear.py:61): scaled by r"
    numbered = {r["id"]: r["cause_ids"] for r in with_cause_ids(ROWS, overview)}
    assert numbered == {"ann": ["C1", "C2"], "bob": ["C1"], "cy": ["C2"], "dee": ["C1"], "eve": []}


def test_the_overview_is_in_the_markdown_and_its_csv():
    overview = class_overview(ROWS)
    text = gradebook_markdown(ROWS, {}, overview)
    head, students = text.split("## Students")
    assert "## Common mistakes" in head
    assert "| C1 | `nonlinear.compute_meas_obs_jacobian`: the range row" in head
    assert "| 3 | ann, bob, dee |" in head
    assert "[eve](cards/eve/report.md)" in students
    table = list(csv.DictReader(io.StringIO(to_csv(overview, CAUSE_COLUMNS))))
    assert table[1] == {
        "cause": "C2",
        "function": "linear.create_linear_system",
        "mistake": "sign flip (3 blocks)",
        "students": "2",
        "ids": "ann; cy",
    }
    assert "Common mistakes" not in gradebook_markdown([_row("eve", verdict="pass")], {})
