"""Native SE(2) Gauss-Newton / LM: the whole-graph linearization by central differences, the
optimum against scipy.optimize.least_squares, every linear solver, both gauges."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.optimize
from pose_graph_helpers import drifting_corridor, random_pose_graph

from native.pose_graph import se2
from native.pose_graph.linearization import cost, linearize, whiten
from native.pose_graph.solver import PoseGraphSolverConfig, retract, solve_pose_graph
from native.schema.pose_graph import PoseGraphLayout
from native.solvers.registry import available_methods
from slam_gtsam.pose_graph import PoseGraphGtsamConfig, solve_pose_graph_gtsam

METHODS = list(available_methods())


@pytest.fixture(scope="module")
def graph():
    return random_pose_graph(np.random.default_rng(11))[0]


def test_linearization_by_central_differences(graph) -> None:
    wg = whiten(graph, graph.poses)
    A, b = linearize(wg, graph.poses, graph.landmarks)
    assert A.shape == (graph.n_rows, graph.layout.n_cols)
    np.testing.assert_allclose(b @ b, cost(wg, graph.poses, graph.landmarks), rtol=1e-14)
    rng = np.random.default_rng(12)
    h = 1e-6
    for _ in range(3):
        d = rng.normal(size=A.shape[1])
        hi = linearize(wg, *retract(wg, graph.poses, graph.landmarks, h * d))[1]
        lo = linearize(wg, *retract(wg, graph.poses, graph.landmarks, -h * d))[1]
        np.testing.assert_allclose(
            A @ d, -(hi - lo) / (2 * h), rtol=0, atol=1e-6 * np.abs(A @ d).max()
        )


def _scipy_optimum(graph, x0):
    """Independent oracle: least_squares over raw (x, y, theta, lx, ly) of the whitened residual."""
    wg = whiten(graph, graph.poses)
    n, m = graph.n_poses, graph.n_landmarks

    def fun(x):
        poses = x[: 3 * n].reshape(n, 3)
        return linearize(wg, poses, x[3 * n :].reshape(m, 2))[1]

    sol = scipy.optimize.least_squares(fun, x0, xtol=1e-15, ftol=1e-15, gtol=1e-15, method="lm")
    return sol.x[: 3 * n].reshape(n, 3), sol.x[3 * n :].reshape(m, 2), 2 * sol.cost


def test_gauss_newton_reaches_the_least_squares_optimum(graph) -> None:
    result = solve_pose_graph(graph)
    x0 = np.concatenate([graph.poses.ravel(), graph.landmarks.ravel()])
    poses, landmarks, chi2 = _scipy_optimum(graph, x0)
    assert result.converged, result.notes
    print(f"native chi2 {result.cost:.12g}, scipy {chi2:.12g}, {result.iterations} iterations")
    np.testing.assert_allclose(result.cost, chi2, rtol=1e-10)
    np.testing.assert_allclose(result.poses[:, :2], poses[:, :2], rtol=0, atol=1e-8)
    np.testing.assert_allclose(se2.wrap_angle(result.poses[:, 2] - poses[:, 2]), 0, atol=1e-8)
    np.testing.assert_allclose(result.landmarks, landmarks, rtol=0, atol=1e-8)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("optimizer", ["gn", "lm"])
def test_every_linear_solver_reaches_one_optimum(graph, method: str, optimizer: str) -> None:
    reference = solve_pose_graph(graph)
    result = solve_pose_graph(graph, PoseGraphSolverConfig(optimizer=optimizer, method=method))
    assert result.converged, result.notes
    np.testing.assert_allclose(result.cost, reference.cost, rtol=1e-10)
    np.testing.assert_allclose(result.poses, reference.poses, rtol=0, atol=1e-8)
    assert [r.cost_after for r in result.trace if r.accepted] == sorted(
        (r.cost_after for r in result.trace if r.accepted), reverse=True
    )


def test_fixed_gauge_keeps_pose_zero_and_matches_the_prior(graph) -> None:
    fixed = dataclasses.replace(graph, gauge="fixed")
    a, b = solve_pose_graph(fixed), solve_pose_graph(graph)
    np.testing.assert_array_equal(a.poses[0], graph.poses[0])
    assert linearize(whiten(fixed, fixed.poses), fixed.poses, fixed.landmarks)[0].shape[1] == (
        graph.layout.n_cols - 3
    )
    np.testing.assert_allclose(a.cost, b.cost, rtol=1e-9)
    np.testing.assert_allclose(a.poses, b.poses, rtol=0, atol=1e-7)


def test_g2o_convention_has_a_nearby_but_different_optimum(graph) -> None:
    g, r = solve_pose_graph(graph), solve_pose_graph(graph, PoseGraphSolverConfig(convention="g2o"))
    assert r.converged
    assert g.converged
    gap = abs(r.cost - g.cost) / g.cost
    print(f"chi2 gtsam {g.cost:.10g}, g2o {r.cost:.10g}, relative gap {gap:.3g}")
    assert 1e-12 < gap < 1e-2


def test_unconverged_run_says_why() -> None:
    graph, truth, _ = random_pose_graph(np.random.default_rng(13), noise=0.3)
    wild = dataclasses.replace(
        graph, poses=se2.retract(truth, 3.0 * np.random.default_rng(1).normal(size=truth.shape))
    )
    result = solve_pose_graph(wild, PoseGraphSolverConfig(max_iterations=3))
    assert not result.converged
    assert result.notes, "an unconverged run says why"


def test_estimate_to_json_is_plain(graph) -> None:
    import json

    result = solve_pose_graph(graph)
    doc = json.loads(json.dumps(result.to_json_dict()))
    assert doc["backend"] == "native"
    assert doc["method"] == "gn/cholmod"
    assert len(doc["poses"]) == graph.n_poses
    assert doc["iterations"] == len(doc["trace"]) == result.iterations


@pytest.mark.parametrize("gauge", ["prior", "fixed"])
def test_marginals_are_blocks_of_the_dense_inverse(graph, gauge: str) -> None:
    from native.pose_graph.marginals import marginal_covariances

    g = dataclasses.replace(graph, gauge=gauge)
    result = solve_pose_graph(g)
    wg = whiten(g, g.poses)
    A, _ = linearize(wg, result.poses, result.landmarks)
    inverse = np.linalg.inv((A.T @ A).toarray())
    pose_cov, lm_cov = marginal_covariances(wg, result.poses, result.landmarks)
    shift = 3 if gauge == "fixed" else 0
    for i in range(1, g.n_poses):
        c = 3 * i - shift
        np.testing.assert_allclose(pose_cov[i], inverse[c : c + 3, c : c + 3], rtol=1e-9)
    for j in range(g.n_landmarks):
        c = 3 * g.n_poses + 2 * j - shift
        np.testing.assert_allclose(lm_cov[j], inverse[c : c + 2, c : c + 2], rtol=1e-9)
    if gauge == "fixed":
        np.testing.assert_array_equal(pose_cov[0], np.zeros((3, 3)))


def test_levenberg_marquardt_does_not_give_up_early() -> None:
    """Over a hundred accepted steps from a start rotated far from the loop closures: lambda
    stays within its bounds, rejections end only at its upper bound, and the run reaches
    GTSAM's LM optimum."""
    graph = drifting_corridor()
    config = PoseGraphSolverConfig(optimizer="lm", max_iterations=1000)
    result = solve_pose_graph(graph, config)
    accepted = [r for r in result.trace if r.accepted]
    dampings = [r.damping for r in result.trace if r.damping is not None]
    print(f"{len(accepted)} accepted, {len(result.trace)} solves, chi2 {result.cost:.12g}")
    assert result.converged, result.notes
    assert len(accepted) > 100
    assert min(dampings) >= config.min_damping
    assert max(dampings) < config.max_damping
    reference = solve_pose_graph_gtsam(
        graph, PoseGraphGtsamConfig(optimizer="lm", max_iterations=1000)
    )
    print(f"GTSAM LM chi2 {reference.cost:.12g} after {reference.iterations} iterations")
    assert result.cost <= reference.cost * (1 + 1e-9)


def test_unconverged_levenberg_marquardt_says_what_to_try() -> None:
    result = solve_pose_graph(
        drifting_corridor(), PoseGraphSolverConfig(optimizer="lm", max_iterations=20)
    )
    assert not result.converged
    assert result.iterations == 20
    assert "--max-iterations 40" in result.notes[-1], result.notes
    assert "--initial chordal" in result.notes[-1], result.notes


def test_levenberg_marquardt_gives_up_at_the_damping_bound_not_a_count() -> None:
    """A step that needs more damping than the bound allows: the run ends when lambda
    reaches the bound (after exactly the rejections that takes), saying why."""
    config = PoseGraphSolverConfig(
        optimizer="lm", initial_damping=1e-10, min_damping=1e-10, max_damping=1e-6
    )
    result = solve_pose_graph(drifting_corridor(), config)
    assert not result.converged
    rejected = [r for r in result.trace if not r.accepted]
    assert rejected, "this start needs more damping than 1e-6"
    assert result.trace[-1].accepted is False
    assert "upper bound" in result.notes[-1], result.notes
    assert "--initial chordal" in result.notes[-1], result.notes


def test_layout_join_is_the_inverse_of_split() -> None:
    """``PoseGraphLayout.join`` puts pose and landmark steps where `split` reads them."""
    layout = PoseGraphLayout(n_poses=4, n_landmarks=3)
    delta = np.arange(layout.n_cols, dtype=float)
    poses, landmarks = layout.split(delta)
    np.testing.assert_array_equal(layout.join(poses, landmarks), delta)
    assert poses[1].tolist() == [3.0, 4.0, 5.0]
    assert landmarks[0].tolist() == [12.0, 13.0]
    with pytest.raises(ValueError, match="landmark steps have shape"):
        layout.join(poses, landmarks[:2])  # a landmark missing
