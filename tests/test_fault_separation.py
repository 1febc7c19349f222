"""The faults' separation: each fault on each dataset it applies to, its effect in the
agreement rule's own units (``compare --list-faults --separation``). On a small course file and
a small pose graph every applicable fault is caught (ratio > 1, or the linearization check
fails), the row without a fault agrees, and the ratio is the rule's figure over its tolerance,
recomputed here from `compare.checks.agreement.agree`."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import DATA_DIR
from helpers import assert_one_line_error, random_linear_dataset, run_cli
from public_data import data_path

import slam_gtsam
from compare.checks.agreement import Criterion, agree
from compare.checks.matrix import start_point
from compare.faults import FAULTS, get_fault, solve_with_fault
from compare.faults.separation import (
    NO_FAULT,
    RULE_ROWS,
    course_separation,
    pose_graph_separation,
    ratio,
    separation_table,
    worst_ratio,
)
from compare.problem import course_problem
from native import io
from native.schema.dataset import load

COURSE_FILE = DATA_DIR / "sim_bearing_range.npz"
"""Small, anisotropic and correlated, bearing-range: every course fault applies and shows."""
POSE_GRAPH_FILE = "simulation-pose-landmark.g2o"
"""Small, with landmarks and a gauge prior: every pose-graph fault applies."""


@pytest.fixture(scope="module")
def course_rows():
    return course_separation(load(COURSE_FILE))


@pytest.fixture(scope="module")
def graph_rows():
    return pose_graph_separation(io.read(data_path(POSE_GRAPH_FILE)))


def _check_caught(rows, variables: str) -> None:
    by_name = {r.name: r for r in rows}
    assert set(by_name) == {NO_FAULT, *FAULTS}, sorted(by_name)
    baseline = by_name[NO_FAULT]
    assert baseline.caught_by == "agrees", baseline.cells()
    assert baseline.estimate[0] <= 1.0
    for name, fault in FAULTS.items():
        row = by_name[name]
        if fault.variables != variables:
            assert not row.applicable
            assert row.agreement is None
            assert "it is a mistake of" in row.reason, row.reason
            continue
        assert row.applicable, row.reason
        assert row.caught, row.cells()
        value, which = row.estimate
        assert any(which == r or which.startswith(r + " ") for r in RULE_ROWS), which
        assert value > 1.0 or not row.linearization.passed, row.cells()


def test_every_course_fault_is_caught_on_a_small_course_file(course_rows) -> None:
    _check_caught(course_rows, "position")
    # on this dataset every course fault moves the estimate itself far beyond the rule
    for row in course_rows:
        if row.applicable and row.fault is not None:
            assert row.estimate[0] > 100.0, row.cells()


def test_every_pose_graph_fault_is_caught_on_a_small_pose_graph(graph_rows) -> None:
    _check_caught(graph_rows, "pose")
    # the gauge held on pose 1 instead of pose 0 barely moves this graph's estimate (its first
    # edge is the same at the start and at the optimum): the linearization check catches it
    (gauge,) = [r for r in graph_rows if r.name == "gauge_wrong_pose"]
    assert gauge.caught_by in ("linearization only", "estimate and linearization"), gauge.cells()
    assert worst_ratio(gauge.linearization.criteria)[0] > 100.0


def test_the_ratio_is_the_rules_figure_over_its_tolerance(course_rows) -> None:
    """Recomputed from the rule, not read from the table: the faulty run again, judged by
    `agree` in the dataset's exact cost, gives the row's ratio; and each ratio is a judged
    row's value over its tolerance, the optimality row being λ over τ."""
    dataset = load(COURSE_FILE)
    x0 = start_point(dataset)
    reference = slam_gtsam.solve(dataset, slam_gtsam.GtsamConfig(), initial=x0)
    faulty = solve_with_fault(dataset, get_fault("odometry_reversed"), "qr_colamd", initial=x0)
    verdict = agree(faulty, reference, course_problem(dataset))
    judged = [c for c in verdict.criteria if c.name in RULE_ROWS]
    expected = max(c.value / c.tolerance for c in judged)
    (row,) = [r for r in course_rows if r.name == "odometry_reversed"]
    assert row.estimate[0] == pytest.approx(expected, rel=1e-9)
    assert not verdict.passed
    for r in course_rows:
        if r.agreement is None:
            continue
        oa = r.agreement.optimality_a
        (opt,) = [c for c in r.agreement.criteria if c.name == "optimality"]
        assert (opt.value, opt.tolerance) == (oa.decrement, oa.resolution)
        rows = [c for c in r.agreement.criteria if c.name in RULE_ROWS]
        assert r.estimate[0] == max(ratio(c) for c in rows)


def test_a_fault_that_cannot_show_is_not_caught() -> None:
    """Diagonal covariances: dropping their (zero) correlation changes nothing, and the table
    says so with the condition for the fault to show."""
    dataset = random_linear_dataset(np.random.default_rng(5), full_covariance=False)
    rows = course_separation(dataset, [FAULTS["correlation_ignored"], FAULTS["odometry_reversed"]])
    by_name = {r.name: r for r in rows}
    quiet = by_name["correlation_ignored"]
    assert quiet.caught_by == "not caught", quiet.cells()
    assert quiet.estimate[0] <= 1.0
    assert "shows only with a covariance with non-zero correlation" in quiet.cells()[-1]
    assert by_name["odometry_reversed"].caught


def test_ratio_of_failed_and_zero_figures() -> None:
    assert ratio(Criterion("x", math.nan, 1.0)) == math.inf  # a NaN estimate fails every row
    assert ratio(Criterion("x", 0.0, 0.0)) == 0.0
    assert ratio(Criterion("x", 1e-30, 0.0)) == math.inf
    assert ratio(Criterion("x", 3.0, 2.0)) == 1.5
    assert worst_ratio([Criterion("a", math.nan, 1.0), Criterion("b", 5.0, 1.0)]) == (
        math.inf,
        "a (NaN)",
    )
    assert math.isnan(worst_ratio([Criterion("a", 5.0, 1.0, judged=False)])[0])


def test_table_lists_inapplicable_pairs_as_rows(course_rows, graph_rows) -> None:
    text = separation_table([*course_rows, *graph_rows])
    lines = text.splitlines()
    assert lines[0].split()[:4] == ["fault", "dataset", "ratio", "row"]
    assert lines[1].startswith(NO_FAULT)
    (line,) = [x for x in lines if x.startswith("heading_unwrapped") and "sim_bearing" in x]
    assert "not applicable: it is a mistake of pose-graph code" in line
    (line,) = [x for x in lines if x.startswith("jacobian_sign") and "simulation-pose" in x]
    assert "not applicable: it is a mistake of the course's code" in line


def test_cli_separation_prints_the_table_and_writes_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "separation.json"
    code, out, err = run_cli(
        capsys, "compare", "--list-faults", "--separation", DATA_DIR / "sim_linear.npz",
        "--json", path,
    )  # fmt: skip
    assert code == 0, out + err
    assert "bearing_unwrapped" in out
    assert "not applicable: it needs bearing_range factors, and sim_linear has" in out
    assert "6 applicable (fault, dataset) pair(s): 6 caught, 0 not; 8 not applicable" in out
    document = json.loads(path.read_text())
    assert document["schema"].startswith("slam-xcheck.compare/")
    assert document["all_caught"] is True
    assert document["baseline_agrees"] is True
    entries = {e["fault"]: e for e in document["separation"]}
    assert entries[None]["caught_by"] == "agrees"
    assert entries["missing_prior"]["ratio"] > 1.0
    assert entries["missing_prior"]["ratio_row"] in RULE_ROWS
    assert entries["heading_unwrapped"]["applicable"] is False


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--separation", "{data}"], "--separation goes with --list-faults"),
        (["--list-faults", "--separation"], "--separation needs DATA"),
        (["--list-faults", "{data}"], "--list-faults takes no DATA"),
        (["--list-faults", "--separation", "{data}", "--inject", "jacobian_sign"], "--inject"),
    ],
)
def test_cli_separation_usage_errors(
    argv: list[str], fragment: str, capsys: pytest.CaptureFixture[str]
) -> None:
    data = str(DATA_DIR / "sim_linear.npz")
    code, _, err = run_cli(capsys, "compare", *[a.replace("{data}", data) for a in argv])
    assert_one_line_error(code, err, fragment)
