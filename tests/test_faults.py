"""The fault catalogue: every injected fault is caught and pinned on the right factor type.

Per fault and dataset `compare.faults.inject` runs the native pipeline with the fault against
unmodified GTSAM. Required: wherever the fault changes the answer (the faulty native result
disagrees with the unmodified one), some check fails and the diagnosis names exactly the
fault's factor types; a fault that cannot occur in a model's code is "not applicable"; the
unmodified code is never flagged. The project's own datasets (``data/``) have anisotropic,
correlated covariances, so every fault shows on at least one of them; the course files are
isotropic, so the correlation fault cannot show there.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from conftest import DATA_DIR, course_path

import slam_gtsam
from compare.checks.diagnostics import diagnose
from compare.checks.linearization import compare_linearization
from compare.checks.matrix import NativeSide, linear_result, run_matrix
from compare.faults import (
    FAULT_NAMES,
    FAULTS,
    catalogue_table,
    faulty_cost,
    faulty_linearize,
    get_fault,
    inject,
    solve_with_fault,
)
from compare.problem import course_problem
from native.course.initialization import initial_state
from native.course.linearization import cost, linearize
from native.schema.dataset import load
from native.solvers.gauss_newton import GaussNewtonConfig
from slam_gtsam import GtsamConfig

COURSE_FAULTS = tuple(n for n, f in FAULTS.items() if f.variables == "position")
"""The faults of the course's code (the pose graphs' are in tests/test_faults_pose_graph.py)."""
POSE_GRAPH_FAULTS = tuple(n for n in FAULT_NAMES if n not in COURSE_FAULTS)

PROJECT_FILES = ("sim_linear", "sim_linear_loop", "sim_bearing_range")
FAST_METHODS = ("lu_colamd", "qr_colamd")
"""Two solver families (AᵀA and QR) keep the fault runs quick; the CLI tests run them all."""

HARNESS_ATOL = 0.0
"""The harness without a fault must rebuild native's system exactly: it calls the same
functions in the same order, so not even rounding may differ."""


def project(name: str):
    return load(DATA_DIR / f"{name}.npz")


def start(dataset):
    return np.zeros(dataset.n_cols) if dataset.model == "linear" else initial_state(dataset)


@pytest.mark.parametrize("name", PROJECT_FILES)
def test_fault_harness_without_fault_reproduces_native_linearize(name: str) -> None:
    dataset = project(name)
    rng = np.random.default_rng(7)
    for x in (start(dataset), start(dataset) + rng.normal(0.0, 0.05, dataset.n_cols)):
        A, b = linearize(dataset, x)
        A_h, b_h = faulty_linearize(None, dataset, x)
        np.testing.assert_allclose(A_h.toarray(), A.toarray(), rtol=0, atol=HARNESS_ATOL)
        np.testing.assert_allclose(b_h, b, rtol=0, atol=HARNESS_ATOL)
        np.testing.assert_allclose(faulty_cost(None, dataset, x), cost(dataset, x), rtol=1e-15)


@pytest.mark.parametrize("fault", COURSE_FAULTS)
def test_fault_cost_is_the_faulty_residual_norm(fault: str) -> None:
    dataset = project("sim_bearing_range")
    x = start(dataset)
    _, b = faulty_linearize(get_fault(fault), dataset, x)
    np.testing.assert_allclose(faulty_cost(get_fault(fault), dataset, x), b @ b, rtol=1e-12)


@pytest.mark.parametrize("name", PROJECT_FILES)
@pytest.mark.parametrize("fault", COURSE_FAULTS)
def test_fault_detected_on_project_data(fault: str, name: str) -> None:
    dataset = project(name)
    report = inject(dataset, fault, FAST_METHODS, marginal_variables=None)
    spec = FAULTS[fault]
    if not spec.applies_to(course_problem(dataset)):
        assert report.status == "not applicable", report.headline()
        assert not report.detected
        assert report.matrix is None
        return
    assert report.changes_answer, f"{fault} leaves {name} unchanged:\n{report.effect}"
    assert report.status == "detected", report.pretty_str()
    assert report.diagnosis is not None
    assert set(report.diagnosis.differing_kinds) == set(spec.factor_kinds), report.pretty_str()
    for kind in spec.factor_kinds:
        assert f"{kind}" in report.diagnosis.summary.split(" differ")[0], report.diagnosis.summary
    others = [k for k in ("prior", "odometry", "landmark") if k not in spec.factor_kinds]
    assert set(report.diagnosis.agreeing_kinds) == set(others), report.pretty_str()


@pytest.mark.parametrize("fault", COURSE_FAULTS)
def test_fault_shows_on_some_project_dataset(fault: str) -> None:
    spec = FAULTS[fault]
    shown = []
    for name in PROJECT_FILES:
        dataset = project(name)
        if not spec.applies_to(course_problem(dataset)):
            continue
        faulty = solve_with_fault(dataset, spec, "lu_colamd")
        clean = solve_with_fault(dataset, None, "lu_colamd")
        change = float(np.max(np.abs(faulty.state - clean.state)))
        if change > 1e-6 or abs(faulty.cost - clean.cost) > 1e-6 * clean.cost:
            shown.append(name)
    assert shown, f"{fault} changes nothing on any of {PROJECT_FILES}"


@pytest.mark.parametrize("fault", COURSE_FAULTS)
@pytest.mark.parametrize("name", ["2d_linear_loop", "2d_nonlinear"])
def test_fault_on_course_file(fault: str, name: str) -> None:
    dataset = load(course_path(name))
    report = inject(dataset, fault, ("lu_colamd",), marginal_variables=None)
    spec = FAULTS[fault]
    if not spec.applies_to(course_problem(dataset)):
        assert report.status == "not applicable"
    elif report.changes_answer:
        assert report.status == "detected", report.pretty_str()
        assert set(report.diagnosis.differing_kinds) == set(spec.factor_kinds)
    else:
        assert report.status == "no effect", report.pretty_str()
        assert spec.shows_when, f"{fault} is expected to show everywhere"


def test_fault_correlation_cannot_show_on_isotropic_course_file() -> None:
    dataset = load(course_path("2d_linear_loop"))
    assert dataset.sigma_odom[0, 1] == 0.0
    assert dataset.sigma_landmark[0, 1] == 0.0
    report = inject(dataset, "correlation_ignored", ("lu_colamd",), marginal_variables=None)
    assert report.status == "no effect", report.pretty_str()
    assert not report.detected
    assert report.matrix is not None
    assert report.matrix.passed


@pytest.mark.parametrize("fault", ["jacobian_sign", "odometry_reversed", "missing_prior"])
def test_fault_on_big_course_file(fault: str) -> None:
    dataset = load(course_path("2d_linear"))
    report = inject(dataset, fault, ("cholmod",), marginal_variables=None)
    assert report.status == "detected", report.pretty_str()
    assert set(report.diagnosis.differing_kinds) == set(FAULTS[fault].factor_kinds)


def test_fault_bearing_unwrapped_points_at_the_wrapped_observations() -> None:
    dataset = load(course_path("2d_nonlinear"))
    report = inject(dataset, "bearing_unwrapped", ("lu_colamd",), marginal_variables=None)
    (landmark,) = [k for k in report.diagnosis.kinds if k.kind == "landmark"]
    first = landmark.first
    assert first is not None
    # The residual is off by a multiple of 2π exactly where the measured bearing minus the
    # predicted one leaves [-π, π): the first such observation is the first one listed.
    trajectory, landmarks = dataset.layout.split(initial_state(dataset))
    delta = landmarks[dataset.landmark_idx] - trajectory[dataset.pose_idx]
    raw = dataset.measurements[:, 0] - np.arctan2(delta[:, 1], delta[:, 0])
    crossing = np.flatnonzero((raw < -np.pi) | (raw >= np.pi))
    assert first.index == crossing[0]
    assert landmark.n_mismatched == crossing.size
    assert landmark.failed_aspects == ("gradient Aᵢᵀbᵢ",), landmark.failed_aspects


def test_fault_off_by_one_shows_as_wrong_columns() -> None:
    dataset = project("sim_linear")
    report = inject(dataset, "landmark_off_by_one", ("lu_colamd",), marginal_variables=None)
    (landmark,) = [k for k in report.diagnosis.kinds if k.kind == "landmark"]
    assert "structure" in landmark.failed_aspects
    assert "index error" in landmark.explanation()


def test_fault_reversed_odometry_keeps_the_information() -> None:
    # H = [I, -I] instead of [-I, I]: AᵢᵀAᵢ is unchanged, only Aᵢᵀbᵢ flips.
    dataset = project("sim_linear_loop")
    report = inject(dataset, "odometry_reversed", ("lu_colamd",), marginal_variables=None)
    (odometry,) = [k for k in report.diagnosis.kinds if k.kind == "odometry"]
    assert odometry.failed_aspects == ("gradient Aᵢᵀbᵢ",)


def test_fault_failed_run_is_a_nan_result_that_disagrees() -> None:
    # Without the prior AᵀA is singular: CHOLMOD refuses it. The run becomes a NaN result
    # with the failure in its notes, and the comparison flags it (not a crash).
    dataset = project("sim_linear")
    result = solve_with_fault(dataset, get_fault("missing_prior"), "cholmod")
    assert np.isnan(result.cost)
    assert np.all(np.isnan(result.state))
    assert result.notes[0].startswith("failed: "), result.notes
    report = inject(dataset, "missing_prior", ("cholmod", "lu_colamd"), marginal_variables=None)
    assert report.status == "detected"
    failing = report.diagnosis.failing_results
    assert "native:cholmod[missing_prior]" in failing


def test_fault_not_applicable_to_linear_model() -> None:
    dataset = project("sim_linear")
    for fault in ("bearing_unwrapped", "bearing_range_swapped"):
        report = inject(dataset, fault)
        assert report.status == "not applicable"
        assert "not applicable" in report.headline().lower()
        assert "needs bearing_range factors" in report.headline(), report.headline()
        with pytest.raises(ValueError, match="does not apply to sim_linear: it needs bearing"):
            solve_with_fault(dataset, get_fault(fault), "lu_colamd")


@pytest.mark.parametrize("fault", POSE_GRAPH_FAULTS)
def test_pose_graph_fault_not_applicable_to_a_course_dataset(fault: str) -> None:
    dataset = project("sim_bearing_range")
    report = inject(dataset, fault, FAST_METHODS, marginal_variables=None)
    assert report.status == "not applicable", report.headline()
    assert report.matrix is None
    assert "robot positions without heading" in report.headline(), report.headline()
    assert not FAULTS[fault].applies_to(course_problem(dataset))


def test_every_fault_says_where_it_applies() -> None:
    """One record type: each fault names its pose variables and the problem-model factor
    kinds it changes; the diagnosis kinds follow from those."""
    for fault in FAULTS.values():
        assert fault.variables in ("position", "pose"), fault
        assert fault.factors, fault
        assert fault.factor_kinds, fault
    assert FAULTS["odometry_reversed"].factor_kinds == ("odometry",)
    assert FAULTS["sigma_inverse"].factor_kinds == ("odometry", "landmark")
    assert FAULTS["landmark_xy_sign"].factor_kinds == ("landmark_xy",)
    assert FAULTS["bearing_unwrapped"].models == ("bearing_range",)
    assert FAULTS["jacobian_sign"].models == ("linear", "bearing_range")
    assert FAULTS["heading_unwrapped"].models == ("pose_graph",)


def quick_configurations(model: str) -> tuple[slam_gtsam.GtsamConfig, ...]:
    """Every GTSAM configuration of the model but the iterative ones on linear data (those
    take many iterations there for the same answer; `tests/test_agreement_*` runs them)."""
    configs = slam_gtsam.configurations(model)  # type: ignore[arg-type]
    return tuple(c for c in configs if model != "linear" or c.optimizer == "direct")


@pytest.mark.parametrize("name", PROJECT_FILES)
def test_unmodified_pipeline_never_flagged(name: str) -> None:
    dataset = project(name)
    matrix = run_matrix(
        dataset, gtsam_configs=quick_configurations(dataset.model), marginal_variables=20
    )
    diagnosis = diagnose(matrix)
    assert matrix.passed, matrix.pretty_str()
    assert diagnosis.passed
    assert diagnosis.summary.startswith("everything agrees"), diagnosis.summary
    assert diagnosis.differing_kinds == ()
    assert not diagnosis.failing_results


def test_fault_unknown_name_lists_the_catalogue() -> None:
    with pytest.raises(ValueError, match="unknown fault 'sign'; choose one of jacobian_sign"):
        get_fault("sign")


def test_fault_catalogue_table_and_json(tmp_path: Path) -> None:
    table = catalogue_table()
    for name in FAULT_NAMES:
        (line,) = [row for row in table.splitlines() if row.startswith(f"{name} ")]
        assert f"{FAULTS[name].variables} variables" in line, line
    report = inject(project("sim_linear_loop"), "sigma_inverse", ("lu_colamd",))
    path = tmp_path / "fault.json"
    path.write_text(json.dumps(report.to_json_dict()))
    loaded = json.loads(path.read_text())
    assert loaded["status"] == "detected"
    assert loaded["diagnosis"]["differing_kinds"] == ["odometry", "landmark"]
    assert loaded["fault"]["name"] == "sigma_inverse"
    assert loaded["fault"]["variables"] == "position"
    assert loaded["fault"]["factors"] == ["displacement", "landmark", "bearing_range"]


def test_fault_matrix_prints_each_failing_pair_once() -> None:
    # With one GTSAM configuration every cell is a pair already judged against the
    # reference; with two, the cells against the other configuration are new pairs.
    dataset = project("sim_linear")
    configs = (slam_gtsam.GtsamConfig(), slam_gtsam.GtsamConfig(ordering="natural"))
    for gtsam_configs in (configs[:1], configs):
        report = inject(dataset, "odometry_reversed", FAST_METHODS, gtsam_configs)
        assert report.matrix is not None
        text = report.matrix.pretty_str()
        failing = [*report.matrix.versus_reference, *report.matrix.cells]
        assert not any(a.passed for a in failing[: len(FAST_METHODS)]), text
        for a in failing:
            if not a.passed:
                assert text.count(f"\n{a.a_label} vs {a.b_label}: ") == 1, text


def test_diagnosis_blames_the_solver_when_every_factor_agrees() -> None:
    # One native solver returns its estimate moved by 1e-6 m (a solver that stopped short):
    # the rule fails it (it is no longer the optimum), while every factor agrees at the
    # start point and the other solvers agree: the diagnosis names that solver alone.
    dataset = project("sim_linear")
    system = linearize(dataset, np.zeros(dataset.n_cols))

    def solve(method: str):
        result = linear_result(dataset, system, method)
        if method != "pinv":
            return result
        moved = result.trajectory.copy()
        moved[-1] += 1e-6
        return dataclasses.replace(result, trajectory=moved)

    side = NativeSide(solve=solve, linearize=linearize)
    matrix = run_matrix(
        dataset, ("pinv", "lu_colamd", "cholmod"), marginal_variables=None, native=side
    )
    diagnosis = diagnose(matrix)
    assert matrix.linearization is not None
    assert matrix.linearization.passed
    assert diagnosis.failing_results == ("native:pinv",), matrix.pretty_str()
    assert diagnosis.differing_kinds == ()
    assert diagnosis.summary.startswith("every factor agrees at the start point"), diagnosis
    assert "native:pinv disagree(s)" in diagnosis.summary
    assert "2 other native solver(s) agree" in diagnosis.summary


def test_diagnosis_when_rows_cannot_be_matched_to_factors() -> None:
    # A system with a factor's rows missing cannot be split by factor type: the diagnosis
    # says so instead of claiming that every factor agrees.
    dataset = project("sim_linear")
    matrix = run_matrix(dataset, ("lu_colamd",), marginal_variables=None)
    A, b = linearize(dataset, start(dataset))
    blocks = slam_gtsam.linearize_factors(dataset, start(dataset))
    truncated = compare_linearization(A[:-2], b[:-2], blocks)
    broken = dataclasses.replace(matrix, linearization=truncated)
    diagnosis = diagnose(broken)
    assert not diagnosis.passed
    assert diagnosis.summary.startswith("the linearizations cannot be matched"), diagnosis
    assert "factor count" in diagnosis.summary


def test_fault_with_levenberg_marquardt_is_judged_against_the_same_optimizer(
    nonlinear_course_file,
) -> None:
    """Run identity is typed: an LM run's unmodified twin is an LM run of the same solver
    (the label ``lm/lu_colamd`` was once parsed back as a solver name, the clean run failed
    with "unknown solver" and an isotropic dataset's no-op fault was reported "missed")."""
    dataset = load(nonlinear_course_file)
    lm = GaussNewtonConfig(lm=True)
    gtsam_lm = (GtsamConfig(optimizer="lm", ordering="colamd"),)
    report = inject(
        dataset, "correlation_ignored", ("lu_colamd",), gtsam_lm, gauss_newton_config=lm
    )
    assert report.status == "no effect", report.pretty_str()
    assert report.effect is not None
    assert report.effect.passed
    assert report.matrix is not None
    (faulty,) = [r for r in report.matrix.results if r.backend == "native"]
    assert (faulty.run.optimizer, faulty.run.solver, faulty.run.fault) == (
        "lm",
        "lu_colamd",
        "correlation_ignored",
    )
    assert faulty.label == "native:lm/lu_colamd[correlation_ignored]"


def test_solve_with_fault_refuses_an_unknown_solver_instead_of_a_nan_result() -> None:
    dataset = load(DATA_DIR / "sim_bearing_range.npz")
    with pytest.raises(ValueError, match="unknown solver 'gn/lu_colamd'"):
        solve_with_fault(dataset, get_fault("sigma_inverse"), "gn/lu_colamd")
