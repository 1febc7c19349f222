"""The agreement rule on pose graphs (`compare.checks.agreement` over
`compare.problem.pose_graph_problem`): its separation is the chi2 change of moving between
two estimates at the optimum, its decrement the distance to the optimum, and two distinct
minima are told apart by the separation even when both are stationary."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pose_graph_helpers import random_pose_graph

from compare.checks.agreement import Judge
from compare.problem import Estimate, pose_graph_problem
from native.pose_graph import se2
from native.pose_graph.initialization import initial_values
from native.pose_graph.solver import solve_pose_graph
from slam_gtsam.pose_graph import build_graph, solve_pose_graph_gtsam, to_values

pytestmark = pytest.mark.agreement


@pytest.fixture(scope="module")
def optimum():  # type: ignore[no-untyped-def]
    graph, _, _ = random_pose_graph(np.random.default_rng(5), n_poses=30, n_landmarks=6)
    start = initial_values(graph)
    native = solve_pose_graph(graph, initial=start)
    reference = solve_pose_graph_gtsam(graph, initial=start)
    assert native.converged, native.notes
    assert reference.converged, reference.notes
    return graph, start, native, reference


def _moved(estimate, rng, size):  # type: ignore[no-untyped-def]
    return dataclasses.replace(
        estimate,
        poses=se2.retract(estimate.poses, size * rng.standard_normal(estimate.poses.shape)),
        landmarks=estimate.landmarks + size * rng.standard_normal(estimate.landmarks.shape),
    )


def test_agreement_rule_native_and_gtsam_on_a_random_graph(optimum) -> None:  # type: ignore[no-untyped-def]
    graph, start, native, reference = optimum
    verdict = Judge(pose_graph_problem(graph, start[0])).agree(native, reference)
    print(verdict.pretty_str())
    assert verdict.passed


def test_agreement_rule_separation_is_the_chi2_change_at_the_optimum(optimum) -> None:  # type: ignore[no-untyped-def]
    """At the optimum (gradient ~ 0), s² = ||A (a ⊖ b)||² is the chi2 change of a small step,
    to second order, measured by GTSAM's own error function."""
    graph, start, native, _ = optimum
    moved = _moved(native, np.random.default_rng(1), 1e-4)
    fg = build_graph(graph, start[0])
    actual = 2 * (
        fg.error(to_values(graph, moved.poses, moved.landmarks))
        - fg.error(to_values(graph, native.poses, native.landmarks))
    )
    verdict = Judge(pose_graph_problem(graph, start[0])).agree(moved, native)
    print(f"s² {verdict.separation**2:.6e}, chi2 change {actual:.6e}")
    np.testing.assert_allclose(verdict.separation**2, actual, rtol=1e-2)


def test_agreement_rule_a_moved_estimate_fails_by_its_decrement(optimum) -> None:  # type: ignore[no-untyped-def]
    graph, start, native, reference = optimum
    judge = Judge(pose_graph_problem(graph, start[0]))
    moved = _moved(native, np.random.default_rng(2), 1e-6)
    verdict = judge.agree(moved, reference)
    print(verdict.pretty_str())
    # it still reports native's chi2, not the one at its own values: caught too
    assert [c.name for c in verdict.failed] == ["optimality", "reported cost"]
    # the decrement is the distance to the optimum: the separation from native's optimum
    lam = judge.optimality(moved).decrement
    np.testing.assert_allclose(lam, judge.agree(moved, native).separation, rtol=1e-3)


def test_agreement_rule_the_optimum_of_another_convention_is_not_optimal_here(optimum) -> None:  # type: ignore[no-untyped-def]
    """The optimum of another cost (g2o's relative-pose residual) is stationary in its own
    cost, not in GTSAM's: judged in GTSAM's it fails, judged in its own it is optimal."""
    graph, start, native, _ = optimum
    from native.pose_graph.solver import PoseGraphSolverConfig

    g2o = solve_pose_graph(graph, PoseGraphSolverConfig(convention="g2o"), initial=start)
    judge = Judge(pose_graph_problem(graph, start[0]))
    verdict = judge.agree(g2o, native)
    print(verdict.pretty_str())
    assert not verdict.passed
    assert "optimality" in {c.name for c in verdict.failed}
    own = Judge(pose_graph_problem(graph, start[0], convention="g2o"))
    assert own.optimality(g2o).optimal, "stationary in its own cost"
    assert not own.optimality(native).optimal
    assert Estimate.of(native).finite
