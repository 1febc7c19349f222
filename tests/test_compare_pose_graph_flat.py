"""`compare.checks.pose_graph`'s flat-valley rule: a shape difference beyond tolerance passes
only when moving between the two estimates changes chi2 by no more than two estimates each
optimal to the cost tolerance can differ (``||A delta||^2 <= 4 cost_rel chi2``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pose_graph_helpers import random_pose_graph

from compare.checks.pose_graph import _chi2_between, _estimate_checks
from compare.tolerances import Tolerances
from native.pose_graph import se2
from native.pose_graph.initialization import initial_values
from slam_gtsam.pose_graph import build_graph, solve_pose_graph_gtsam, to_values


@pytest.fixture(scope="module")
def optimum():  # type: ignore[no-untyped-def]
    graph, _, _ = random_pose_graph(np.random.default_rng(5), n_poses=30, n_landmarks=6)
    start = initial_values(graph)
    reference = solve_pose_graph_gtsam(graph, initial=start)
    assert reference.converged, reference.notes
    return graph, start, reference, build_graph(graph, start[0])


def _moved(reference, poses, landmarks=None):  # type: ignore[no-untyped-def]
    landmarks = reference.landmarks if landmarks is None else landmarks
    return dataclasses.replace(reference, poses=poses, landmarks=landmarks)


def _chi2(graph, fg, estimate) -> float:  # type: ignore[no-untyped-def]
    return 2 * fg.error(to_values(graph, estimate.poses, estimate.landmarks))


def test_chi2_between_is_the_chi2_change_at_the_optimum(optimum) -> None:  # type: ignore[no-untyped-def]
    """At GTSAM's optimum (gradient ~ 0), ``||A delta||^2`` is the chi2 change of a small
    step in every pose and landmark, to second order."""
    graph, start, reference, fg = optimum
    rng = np.random.default_rng(1)
    step = 1e-4 * rng.standard_normal(reference.poses.shape)
    run = _moved(
        reference,
        se2.retract(reference.poses, step),
        reference.landmarks + 1e-4 * rng.standard_normal(reference.landmarks.shape),
    )
    predicted = _chi2_between(graph, run, reference, start[0])
    actual = _chi2(graph, fg, run) - _chi2(graph, fg, reference)
    np.testing.assert_allclose(predicted, actual, rtol=1e-2)
    assert predicted > 0


def _either_side(optimum, metres: float):  # type: ignore[no-untyped-def]
    """Two estimates on either side of GTSAM's optimum, one pose moved by -/+ ``metres``:
    their chi2 agree (the quadratic is symmetric), each is ``q = ||A d||^2`` above the
    optimum, and they are ``||A 2d||^2 = 4 q`` apart."""
    graph, start, reference, fg = optimum
    moved = []
    for sign in (-1.0, 1.0):
        poses = reference.poses.copy()
        poses[graph.n_poses // 2, 0] += sign * metres
        estimate = _moved(reference, poses)
        moved.append(dataclasses.replace(estimate, cost=_chi2(graph, fg, estimate)))
    q = _chi2_between(graph, moved[1], reference, start[0])
    return moved[0], moved[1], q


def _checks(optimum, run, reference, eps: float):  # type: ignore[no-untyped-def]
    graph, start, _, fg = optimum
    tol = dataclasses.replace(Tolerances(), cost_rel=eps / reference.cost)
    own = _chi2(graph, fg, reference)
    out = _estimate_checks(graph, run, reference, fg, own, tol, start[0])
    return {c.name: c for c in out}


def test_estimates_not_both_optimal_still_differ(optimum) -> None:  # type: ignore[no-untyped-def]
    """Each estimate q above the optimum, the tolerance eps = q / 2: their chi2 agree, yet
    neither is optimal to eps, and their separation 4 q exceeds 4 eps: the shape fails."""
    run, reference, q = _either_side(optimum, 1e-3)
    checks = _checks(optimum, run, reference, q / 2)
    assert checks["cost"].passed, checks["cost"]
    assert checks["optimality"].passed, checks["optimality"]
    assert not checks["shape"].passed, checks["shape"]
    assert "flat valley" not in checks["shape"].detail


def test_estimates_both_optimal_pass_as_a_flat_valley(optimum) -> None:  # type: ignore[no-untyped-def]
    """The same two estimates with eps = 2 q (each is optimal to eps): their 1 mm difference,
    far beyond the shape tolerance, passes, labelled with the chi2 change measured."""
    run, reference, q = _either_side(optimum, 1e-3)
    checks = _checks(optimum, run, reference, 2 * q)
    assert checks["shape"].value > checks["shape"].tolerance
    assert checks["shape"].passed, checks["shape"]
    assert "flat valley" in checks["shape"].detail
