"""The per-iteration rule (`compare.checks.iterations`): both sides' step from each of the
reference's iterates, judged to derived bounds. Real runs pass on course files and public
pose graphs; a perturbed step or a different start fails, at the right iteration; every
judged row says what its tolerance was derived from; the model terms (GTSAM's heading hold,
its Pose2 retraction, its cancelling LogmapDerivative) are checked against an oracle."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.sparse
from conftest import course_path
from public_data import data_path, spec

import slam_gtsam
from compare.checks.iterations import (
    GTSAM_EXPMAP_SMALL,
    compare_iterations,
    heading_hold_bound,
    heading_hold_rho,
    retraction_term,
)
from compare.checks.pose_graph_depth import (
    PoseGraphSide,
    _formula_rounding,
    iteration_figure,
    logmap_derivative_rounding,
    native_pose_graph_side,
)
from compare.problem import course_problem
from native.course.linearization import linearize
from native.io import read
from native.pose_graph.factors import gtsam_logmap_derivative
from native.pose_graph.initialization import initial_values
from native.schema.dataset import load
from native.solvers.gauss_newton import gauss_newton
from slam_gtsam.pose_graph import PoseGraphGtsamConfig, solve_pose_graph_gtsam

BEARING_COURSE_FILES = ("2d_nonlinear",)
"""Course files whose Gauss-Newton iterates more than once (the linear ones take one step)."""


def _course_runs(name: str):  # type: ignore[no-untyped-def]
    dataset = load(course_path(name))
    x0 = np.zeros(dataset.n_cols) if dataset.model == "linear" else None
    if x0 is None:
        from native.course.initialization import initial_state

        x0 = initial_state(dataset)
    native = gauss_newton(dataset, method="lu_colamd", initial=x0)
    config = slam_gtsam.GtsamConfig(optimizer="gn")
    gtsam = slam_gtsam.solve(dataset, config, initial=x0)
    return dataset, x0, native, gtsam, config


@pytest.fixture(scope="module", params=("2d_nonlinear", "2d_linear_loop"))
def course_runs(request):  # type: ignore[no-untyped-def]
    return _course_runs(request.param)


def test_course_iterations_pass_with_derived_tolerances(course_runs) -> None:  # type: ignore[no-untyped-def]
    dataset, x0, native, gtsam, config = course_runs
    check = compare_iterations(native, gtsam, dataset=dataset, initial=x0, config=config)
    print(check.pretty_str())
    assert check.passed, check.pretty_str()
    assert check.first_divergence is None
    assert len(check.steps) == len(gtsam.trace)
    for row in check.criteria:
        assert row.judged == (row.name != "iteration costs"), row  # the cost is shown
        assert math.isfinite(row.tolerance), row
        assert row.tolerance > 0, row
        assert "tolerance" in row.detail or "prediction" in row.detail, row.detail
    steps = {c.name: c for c in check.criteria}["iteration steps"]
    assert "compare.checks.solve_bounds" in steps.detail
    assert "iteration" in check.pretty_str()


def test_course_perturbed_step_fails_where_it_starts() -> None:
    dataset, x0, native, gtsam, config = _course_runs("2d_nonlinear")

    def off_after_the_start(d, x, *, prior="unit"):  # type: ignore[no-untyped-def]
        A, b = linearize(d, x, prior=prior)
        if np.array_equal(x, x0):
            return A, b
        return scipy.sparse.csr_array(A * (1.0 + 1e-3)), b  # the step shrinks by 1e-3

    check = compare_iterations(
        native, gtsam, dataset=dataset, initial=x0, config=config, linearize_fn=off_after_the_start
    )
    print(check.pretty_str())
    assert not check.passed
    assert check.first_divergence == 2
    steps = {c.name: c for c in check.criteria}["iteration steps"]
    assert steps.result == "FAIL"
    assert "DISAGREE from iteration 2" in check.pretty_str()
    assert "<- first divergence" in check.pretty_str()


def test_course_different_start_is_iteration_zero() -> None:
    dataset, x0, _, gtsam, config = _course_runs("2d_nonlinear")
    other = gauss_newton(dataset, method="lu_colamd", initial=x0 + 0.05)
    check = compare_iterations(other, gtsam, dataset=dataset, initial=x0, config=config)
    assert check.first_divergence == 0
    start = check.criteria[0]
    assert start.name == "start cost"
    assert start.result == "FAIL", start
    assert "2 eps_chi2" in start.detail


def test_without_a_dataset_nothing_is_judged() -> None:
    _, _, native, gtsam, _ = _course_runs("2d_linear_loop")
    check = compare_iterations(native, gtsam)
    assert check.passed
    assert all(not c.judged for c in check.criteria)
    assert "not judged" in check.criteria[0].detail


def test_heading_hold_bound_scales_with_the_hold() -> None:
    dataset = load(course_path("2d_nonlinear"))
    from native.course.initialization import initial_state

    x = initial_state(dataset)
    rho = heading_hold_rho(dataset, x, 1e-6)
    assert 0 < rho < 1e-3
    np.testing.assert_allclose(heading_hold_rho(dataset, x, 1e-7), rho / 100, rtol=1e-12)
    np.testing.assert_allclose(heading_hold_bound(dataset, x, 2.0, 1e-6), 2 * rho / (1 - rho))
    assert heading_hold_bound(dataset, x, 1.0, 1e6) == math.inf


def test_retraction_term_is_linear_in_the_step() -> None:
    dataset = load(course_path("2d_nonlinear"))
    problem = course_problem(dataset)
    from native.course.initialization import initial_state

    x = initial_state(dataset)
    A, _b = linearize(dataset, x)
    d = gauss_newton(dataset, method="lu_colamd", initial=x).state - x
    one = retraction_term(problem, A, d)
    assert one > 0
    np.testing.assert_allclose(retraction_term(problem, A, 3 * d), 3 * one, rtol=1e-12)
    d_landmarks = d.copy()
    d_landmarks[: 2 * dataset.n_poses] = 0.0
    assert retraction_term(problem, A, d_landmarks) == 0.0  # Point2 landmarks: addition


def test_gtsam_pose2_retraction_stays_within_the_bound() -> None:
    gtsam = pytest.importorskip("gtsam")
    from compare.checks.iterations import TRIG_ULPS, UNIT_ROUNDOFF

    v = np.array([0.25, 0.1])
    e = (TRIG_ULPS + 3) * math.sqrt(2.0) * UNIT_ROUNDOFF / GTSAM_EXPMAP_SMALL
    for w in (0.5e-10, 1.0001e-10, 1.2e-10, 1e-9, 1e-7):
        got = gtsam.Pose2(0.0, 0.0, 0.0).retract(np.array([*v, w]))
        s, c = 1 - w**2 / 6, w / 2  # sin(w)/w and (1 - cos w)/w to O(w³): V(w) v exactly
        exact = np.array([s * v[0] - c * v[1], c * v[0] + s * v[1]])
        error = float(np.hypot(got.x() - exact[0], got.y() - exact[1]))
        print(f"w {w:.4g}: {error:.2e} m <= {e * np.hypot(*v):.2e} m")
        assert error <= e * np.hypot(*v)


def test_logmap_derivative_rounding_bounds_the_formula_in_float64() -> None:
    rng = np.random.default_rng(3)
    alpha = np.concatenate([10 ** rng.uniform(-4.99, -1, 400), [2e-5, 1.001e-5, 3e-6]])
    e = np.column_stack([rng.normal(0, 0.1, alpha.size), rng.normal(0, 0.1, alpha.size), alpha])
    got = gtsam_logmap_derivative(e)
    exact = _formula_long(e)
    error = np.abs(got - exact)
    bound = _formula_rounding(e)
    worst = float(np.max(error / np.maximum(bound, 1e-300), where=bound > 0, initial=0.0))
    print(f"worst float64 error / bound: {worst:.2e}")
    assert np.all(error <= bound + 1e-15 * np.abs(exact)), worst  # one evaluation's error


def _formula_long(e: np.ndarray) -> np.ndarray:
    """GTSAM's formula in extended precision (the oracle for its float64 rounding)."""
    a = e[:, 2].astype(np.longdouble)
    v1, v2 = e[:, 0].astype(np.longdouble), e[:, 1].astype(np.longdouble)
    big = np.abs(a) > 1e-5
    a = np.where(big, a, 1.0)
    h = 0.5 * np.sin(a) / (1 - np.cos(a))
    out = np.zeros((e.shape[0], 3, 3), dtype=np.longdouble)
    out[:, 0, 0] = np.where(big, a * h, 1)
    out[:, 1, 1] = out[:, 0, 0]
    out[:, 0, 1] = np.where(big, -0.5 * a, 0)
    out[:, 1, 0] = np.where(big, 0.5 * a, 0)
    out[:, 0, 2] = np.where(big, v1 / a - v1 * h + 0.5 * v2, 0.5 * v2)
    out[:, 1, 2] = np.where(big, v2 / a - 0.5 * v1 - v2 * h, -0.5 * v1)
    out[:, 2, 2] = 1
    return out.astype(float)


@pytest.fixture(scope="module", params=("intel-sesync.g2o", "simulation-pose-landmark.g2o"))
def pose_graph_runs(request):  # type: ignore[no-untyped-def]
    fmt, ignore, _ = spec(request.param)
    graph = read(data_path(request.param), fmt, ignore_tags=ignore)
    start = initial_values(graph)
    side = native_pose_graph_side(graph, start)
    run = side.solve("cholmod", start)
    reference = solve_pose_graph_gtsam(graph, PoseGraphGtsamConfig(), initial=start)
    return graph, start, side, run, reference


def test_pose_graph_iterations_pass_with_derived_tolerances(pose_graph_runs) -> None:  # type: ignore[no-untyped-def]
    graph, start, side, run, reference = pose_graph_runs
    figure = iteration_figure(run, reference, None, True, graph=graph, side=side, start=start)
    print(f"{graph.name}: {figure.value:.2e} <= {figure.tolerance:.2e}; {figure.detail}")
    assert figure.passed, figure.detail
    assert math.isfinite(figure.tolerance)
    assert figure.value <= figure.tolerance
    assert "LogmapDerivative" in figure.detail
    assert "iteration steps" in figure.detail
    assert "iteration costs" in figure.detail


def test_pose_graph_perturbed_step_fails(pose_graph_runs) -> None:  # type: ignore[no-untyped-def]
    graph, start, side, run, reference = pose_graph_runs

    def shrunk(poses, landmarks, derivative):  # type: ignore[no-untyped-def]
        A, b = side.linearize(poses, landmarks, derivative)
        return scipy.sparse.csr_array(A * (1 + 1e-2)), b  # every step 1% short

    faulty = PoseGraphSide(side.solve, shrunk, side.information, "shrunk steps")
    figure = iteration_figure(run, reference, None, True, graph=graph, side=faulty, start=start)
    print(f"{graph.name}: {figure.value:.2e} vs {figure.tolerance:.2e}; {figure.detail}")
    assert not figure.passed


def test_pose_graph_iterations_need_the_graph(pose_graph_runs) -> None:  # type: ignore[no-untyped-def]
    _, _, _, run, reference = pose_graph_runs
    figure = iteration_figure(run, reference, None, True)
    assert figure.passed
    assert math.isnan(figure.tolerance)
    assert figure.detail.startswith("not judged")


def test_gtsam_iterates_are_handed_out(pose_graph_runs) -> None:  # type: ignore[no-untyped-def]
    graph, start, _, _, reference = pose_graph_runs
    seen: list[tuple[int, np.ndarray]] = []
    again = solve_pose_graph_gtsam(
        graph, PoseGraphGtsamConfig(), initial=start, on_iterate=lambda k, p, _: seen.append((k, p))
    )
    assert [k for k, _ in seen] == list(range(1, len(again.trace) + 1))
    np.testing.assert_allclose(seen[-1][1], again.poses, rtol=0, atol=1e-12)
    assert len(again.trace) == len(reference.trace)


def test_formula_difference_grants_only_rounding_that_happened(pose_graph_runs) -> None:  # type: ignore[no-untyped-def]
    from compare.checks.pose_graph_depth import formula_difference
    from compare.problem import Estimate

    graph, start, side, run, _ = pose_graph_runs
    x = Estimate(run.poses, run.landmarks)
    A, _ = side.linearize(run.poses, run.landmarks, "gtsam")
    E = logmap_derivative_rounding(graph, run.poses, A.shape[1])
    granted = formula_difference(graph, x, start[0], A)
    assert np.all((E - granted).tocoo().data >= 0)  # never more than the formula's bound
    faulty = scipy.sparse.csr_array(A * 1.01)
    assert formula_difference(graph, x, start[0], faulty).sum() <= E.sum()  # not absorbed
    print(f"{graph.name}: granted {granted.max():.2e} of E {E.max():.2e}")


def test_logmap_derivative_rounding_only_in_relative_pose_rows() -> None:
    from pose_graph_helpers import random_pose_graph

    graph, _, _ = random_pose_graph(np.random.default_rng(5), noise=1e-4)
    poses = initial_values(graph)[0]
    E = logmap_derivative_rounding(graph, poses, graph.layout.n_cols)
    assert E.shape == (graph.n_rows, graph.layout.n_cols)
    first = 3 if graph.gauge == "prior" else 0
    rows = np.unique(E.tocoo().row)
    assert rows.size > 0
    assert rows.min() >= first
    assert rows.max() < first + 3 * graph.relative_pose.size
    assert np.all(E.data >= 0)


def test_pose_graph_levenberg_marquardt_steps_are_judged_with_their_damping() -> None:
    from native.pose_graph.solver import PoseGraphSolverConfig

    fmt, ignore, _ = spec("simulation-pose-landmark.g2o")
    graph = read(data_path("simulation-pose-landmark.g2o"), fmt, ignore_tags=ignore)
    start = initial_values(graph)
    native = PoseGraphSolverConfig(optimizer="lm")
    config = PoseGraphGtsamConfig(
        optimizer="lm",
        relative_error_tol=native.cost_tolerance,
        lambda_initial=native.initial_damping,
        lambda_lower_bound=native.min_damping,
        lambda_upper_bound=native.max_damping,
    )
    side = native_pose_graph_side(graph, start, native)
    run = side.solve("cholmod", start)
    reference = solve_pose_graph_gtsam(graph, config, initial=start)
    accepted = [r for r in run.trace if r.accepted]
    assert all(r.damping is not None for r in accepted)
    run = dataclasses.replace(run, trace=tuple(accepted))
    figure = iteration_figure(
        run, reference, None, True, graph=graph, side=side, start=start, config=config
    )
    print(f"{figure.value:.2e} <= {figure.tolerance:.2e}; {figure.detail}")
    assert figure.passed, figure.detail
    unjudged = iteration_figure(run, reference, None, True, graph=graph, side=side, start=start)
    assert unjudged.detail.startswith("not judged")  # LM needs the comparison's GTSAM config
