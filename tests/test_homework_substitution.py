"""Causes first, by substitution: a caller that fails only because its callee does is judged
again with the reference callee, and its failures count under the callee's root cause."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import course_path
from homework.variants import Variant, make_variant

import native
from compare.homework.card import CheckLine, ReportCard, root_causes
from compare.homework.check import HomeworkConfig, check_homework
from compare.homework.checks.substitution import failing_callees, settle
from compare.homework.reference import Reference, bearing_range, factor_table
from compare.homework.sandbox.child import course

JACOBIAN = "nonlinear.compute_meas_obs_jacobian"
SYSTEM = "nonlinear.create_linear_system"

RANGE_ROW_SCALED = Variant(
    (("nonlinear.py", "[-dx / s, -dy / s, dx / s, dy / s],", "[-dx, -dy, dx, dy],"),),
    ("nonlinear", "end_to_end"),
)
"""The range row of the Jacobian off by a geometric factor (r): create_linear_system, the
loop and the script are right, and fail because of it."""

OWN_AND_INHERITED = Variant(
    (
        ("nonlinear.py", "[-dx / s, -dy / s, dx / s, dy / s],", "[-dx, -dy, dx, dy],"),
        ("nonlinear.py", "        residual[0] = warp2pi(residual[0])\n", ""),
    ),
    ("nonlinear",),
)
"""The same Jacobian, and a create_linear_system that also forgets to wrap the bearing."""


@pytest.fixture(scope="module")
def nonlinear_course() -> native.Dataset:
    return native.load(course_path("2d_nonlinear"))


def test_the_reference_callees_agree_with_gtsam(nonlinear_course):
    d = nonlinear_course
    ref = Reference.of(d)
    x = ref.initial
    traj, landmarks = course.init_states(
        np.array(d.odom), np.array(d.observations), d.n_poses, d.n_landmarks
    )
    np.testing.assert_allclose(course.vectorize_state(traj, landmarks), x, rtol=1e-12, atol=1e-9)
    i, j = d.pose_idx[:20], d.landmark_idx[:20]
    r = x[2 * i[:, None] + [0, 1]]
    lm = x[2 * d.n_poses + 2 * j[:, None] + [0, 1]]
    z, H = bearing_range(r, lm)
    for k in range(len(i)):
        got = course.bearing_range_estimation(x, i[k], j[k], d.n_poses)
        np.testing.assert_allclose(got, z[k], rtol=1e-12, atol=1e-12)
        jac = course.compute_meas_obs_jacobian(x, i[k], j[k], d.n_poses)
        np.testing.assert_allclose(jac, H[k], rtol=1e-10, atol=1e-12)
    A, b = course.create_linear_system(
        np.array(x),
        d.odom,
        d.observations,
        d.sigma_odom,
        d.sigma_landmark,
        d.n_poses,
        d.n_landmarks,
    )
    table = factor_table(d, x)
    # Same normal equations as GTSAM's blocks (any whitening square root gives them).
    gram = (A.T @ A).toarray()
    J = np.zeros((d.n_rows, d.n_cols))
    for k in range(len(table.kind)):
        J[2 * k : 2 * k + 2, table.columns[k]] = table.jacobians[k]
    np.testing.assert_allclose(gram, J.T @ J, rtol=1e-9, atol=1e-9 * np.abs(gram).max())
    np.testing.assert_allclose(A.T @ b, J.T @ table.rhs.reshape(-1), rtol=1e-9, atol=1e-6)
    with pytest.raises(ValueError, match="no reference function 'nope'"):
        course.references(["nope"])


def _card(variant: Variant, dataset: native.Dataset, tmp_path) -> tuple[ReportCard, str]:
    """The card of ``variant`` on ``dataset`` (its groups, the default method) and its text."""
    folder = make_variant(variant, tmp_path / "student")
    config = HomeworkConfig(groups=variant.groups, methods=("default",))
    card = check_homework(folder, [dataset], config)
    text = card.pretty_str(width=100)
    print(text)
    return card, text


def test_a_wrong_callee_is_root_cause_one_with_its_consequences_under_it(
    nonlinear_course, tmp_path
):
    card, text = _card(RANGE_ROW_SCALED, nonlinear_course, tmp_path)
    causes = card.root_causes()
    assert len(causes) == 1, text
    (first,) = causes
    assert first.function == JACOBIAN
    assert first.what == "the range row (nonlinear.py:61): scaled by r"
    assert {card.lines[k].function for k in first.lines} == {
        JACOBIAN,
        SYSTEM,
        "nonlinear.py (script)",
    }
    assert first.consequences == (SYSTEM, "nonlinear.py (script)")
    assert "including nonlinear.create_linear_system's blocks, the runs of nonlinear.py" in text
    system = [ln for ln in card.failures() if ln.function == SYSTEM]
    assert system
    assert all(ln.caused_by == (JACOBIAN,) for ln in system)
    assert all("passes with the reference" in ln.diagnosis[0] for ln in system)
    (script,) = [ln for ln in card.failures() if ln.function == "nonlinear.py (script)"]
    assert script.caused_by == (SYSTEM,)  # counted, through it, under the Jacobian's cause
    assert any("reaches GTSAM's optimum: inherited" in d for d in script.diagnosis)
    timing = card.to_json_dict()["timing"]
    phases = [p["phase"] for p in timing["phases"]]
    assert phases == ["start", "reference", "nonlinear", "end_to_end", "close"]
    for p in timing["phases"]:
        assert 0.0 <= p["theirs"] <= p["seconds"]
        assert p["ours"] == pytest.approx(p["seconds"] - p["theirs"])
        assert p["ours_cpu"] >= 0.0
    assert timing["theirs"] + timing["ours"] <= card.seconds
    assert "time: theirs" in text


def test_a_caller_with_its_own_mistake_is_its_own_cause_and_inherits_too(
    nonlinear_course, tmp_path
):
    card, text = _card(OWN_AND_INHERITED, nonlinear_course, tmp_path)
    by_function = {c.function: c for c in card.root_causes()}
    assert set(by_function) == {JACOBIAN, SYSTEM}
    own = by_function[SYSTEM]
    assert "not wrapped" in own.what  # diagnosed with the reference Jacobian in place
    assert own.inherits == (JACOBIAN,)
    assert f"{SYSTEM} fails on its own and also inherits the mistake of {JACOBIAN}" in (
        " ".join(text.split())
    )


def _line(function: str, verdict: str, detail: str = "d", **kw) -> CheckLine:
    return CheckLine(function, "blocks", verdict, "x", detail, ("hypothesis",), **kw)


def test_settle_decides_each_line_by_the_run_with_references():
    own = [_line(SYSTEM, "fail", "3 differ"), _line(SYSTEM, "pass"), _line(SYSTEM, "fail")]
    again = [_line(SYSTEM, "pass"), _line(SYSTEM, "pass"), _line(SYSTEM, "fail", "1 differs")]
    inherited, passed, mixed = settle(own, again, (JACOBIAN,))
    assert inherited.caused_by == (JACOBIAN,)
    assert inherited.detail == "3 differ"
    assert passed == own[1]
    assert mixed.caused_by == ()
    assert mixed.inherits == (JACOBIAN,)
    assert "fails on its own" in mixed.diagnosis[-1]
    same = settle([own[2]], [_line(SYSTEM, "fail")], (JACOBIAN,))
    assert same[0].inherits == ()
    assert same[0].diagnosis == ("hypothesis",)
    assert settle(own, None, (JACOBIAN,)) == own
    assert settle(own, again[:1], (JACOBIAN,)) == own  # not comparable


def test_failing_callees_follow_the_course_call_graph():
    lines = [_line(JACOBIAN, "fail"), _line("nonlinear.warp2pi", "pass"), _line(SYSTEM, "fail")]
    assert failing_callees(SYSTEM, lines) == (JACOBIAN,)
    assert failing_callees("nonlinear.py (script)", lines) == (SYSTEM,)
    assert failing_callees(JACOBIAN, lines) == ()


def test_a_consequence_of_an_inherited_failure_counts_under_the_root():
    lines = (
        _line(JACOBIAN, "fail", caused_by=()),
        _line(SYSTEM, "fail", caused_by=(JACOBIAN,)),
        _line("nonlinear.py (script)", "fail", caused_by=(SYSTEM,)),
    )
    (cause,) = root_causes(lines)
    assert (cause.function, cause.lines) == (JACOBIAN, (0, 1, 2))
    assert cause.consequences == (SYSTEM, "nonlinear.py (script)")
