"""The report card: root causes, the order of failures, collapsed passes, JSON."""

from __future__ import annotations

import json

from compare.homework.card import CheckLine, ReportCard, importance, root_causes
from compare.homework.diagnosis.removed_api import explain

BUILD = "linear.create_linear_system"
LINES = (
    CheckLine(BUILD, "shape of (A, b)", "pass", "d1", "A 10 x 6"),
    CheckLine(
        "nonlinear.warp2pi", "range", "fail", "", "NameError: x", ("reaches; a",), category="crash"
    ),
    CheckLine(
        BUILD, "odometry blocks vs GTSAM", "fail", "d1", "3 of 3 differ", ("wrong W; 3 blocks",)
    ),
    CheckLine(
        BUILD, "odometry blocks vs GTSAM", "fail", "d2", "5 of 5 differ", ("wrong W; 5 blocks",)
    ),
    CheckLine("linear.py (script)", "x vs GTSAM", "fail", "d1", "shape 1 m", caused_by=(BUILD,)),
    CheckLine("solvers.solve_qr", "x", "pass", "d1", "ok", ("a remark",)),
    CheckLine("utils.py", "isolation", "skip", "", "not in the folder"),
)


def test_root_causes_group_one_mistake_and_count_its_consequences():
    causes = root_causes(LINES)
    assert [(c.function, c.what, c.lines) for c in causes] == [
        (BUILD, "wrong W", (2, 3, 4)),
        ("nonlinear.warp2pi", "reaches", (1,)),
    ]
    assert causes[0].explains == 3
    # Wrong values before crashes; a root cause's own lines before its consequences.
    assert importance(LINES) == [2, 3, 4, 1]


def test_a_consequence_without_a_failing_cause_is_its_own_root_cause():
    line = CheckLine("nonlinear.py (script)", "GN", "fail", "d", "diverges", caused_by=("x.y",))
    (cause,) = root_causes((line,))
    assert (cause.function, cause.what, cause.lines) == ("nonlinear.py (script)", "diverges", (0,))


def test_the_card_leads_with_its_summary_and_collapses_passes():
    card = ReportCard("hw", ("d1", "d2"), LINES, environment={"python": "3", "scipy": "1"})
    text = card.pretty_str(width=100)
    head = text.splitlines()
    assert head[1].startswith("FAIL: 2 passed, 4 failed, 1 skipped")
    assert head[2] == "root causes:"
    assert head[3] == f"  1. {BUILD}: wrong W (explains 3 checks, including the runs of linear.py)"
    assert text.index("odometry blocks") < text.index("FAIL  nonlinear.warp2pi")
    assert f"PASS  {BUILD}" in text
    assert "1 check" in text
    assert "shape of (A, b)" not in text  # collapsed
    assert text.count("→ wrong W") == 1  # a repeated root cause is referred to
    assert "→ root cause 1 again (as above)" in text
    assert "solvers.solve_qr: a remark" in text
    assert head[-1] == "environment: python 3, scipy 1"
    verbose = card.pretty_str(width=100, verbose=True)
    assert "shape of (A, b)" in verbose
    only = card.pretty_str(width=100, failures_only=True)
    assert "PASS " not in only
    assert "skip" not in only.split("root causes:")[1]
    data = json.loads(json.dumps(card.to_json_dict()))
    assert len(data["lines"]) == len(LINES)
    assert data["root_causes"][0] == {
        "function": BUILD,
        "what": "wrong W",
        "explains": 3,
        "lines": [2, 3, 4],
        "category": "value",
        "consequences": ["linear.py (script)"],
        "inherits": [],
    }
    assert data["lines"][4]["caused_by"] == [BUILD]
    markdown = card.to_markdown()
    assert f"1. `{BUILD}`: wrong W (explains 3 checks, including the runs of linear.py)" in markdown


def test_removed_library_apis_are_explained_with_their_fix():
    assert "use .toarray()" in explain("AttributeError: 'csr_matrix' object has no attribute 'A'")
    assert "use .conj().T" in explain("AttributeError: 'csc_matrix' object has no attribute 'H'")
    assert "numpy 1.24" in explain("AttributeError: module 'numpy' has no attribute 'float'")
    assert "np.nan" in explain("AttributeError: module 'numpy' has no attribute 'NaN'")
    assert explain("AttributeError: 'list' object has no attribute 'shape'") is None
    assert explain(None) is None
