"""The per-factor linearization rule (`compare.checks.factor_linearization`) and the rounding
of GTSAM's ``LogmapDerivative`` and ``Logmap`` it names (`compare.checks.gtsam_logmap`):
each bound holds against an independent evaluation and is not loose, each fault beyond it
fails, on the course files and on public pose graphs."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse
from public_data import data_path, spec

import slam_gtsam
from compare.checks import factor_linearization as fl
from compare.checks.gtsam_logmap import derivative_rounding, residual_rounding
from compare.checks.linearization import compare_linearization, rhs_rounding
from compare.checks.matrix import start_point
from compare.checks.optimality import GAMMA
from compare.checks.pose_graph_depth import linearization_check, native_pose_graph_side
from compare.tolerances import Tolerances
from native import io
from native.course.linearization import linearize
from native.pose_graph import se2
from native.pose_graph.factors import GTSAM_LOGMAP_SMALL, gtsam_logmap_derivative
from native.pose_graph.initialization import initial_values


def _residuals(rng: np.random.Generator, k: int, lo: float, hi: float) -> np.ndarray:
    """``k`` residuals ``(v1, v2, a)``: |a| log-uniform in [lo, hi], |v| in [1e-6, 1]."""
    a = np.exp(rng.uniform(np.log(lo), np.log(hi), k)) * rng.choice([-1.0, 1.0], k)
    v = rng.normal(size=(k, 2)) * np.exp(rng.uniform(np.log(1e-6), 0.0, (k, 1)))
    return np.column_stack([v, a])


def test_logmap_derivative_cancellation_is_within_its_derived_bound() -> None:
    """GTSAM's closed form (native's copy of its arithmetic) against the exact J_r⁻¹: every
    entry within ``derivative_rounding`` plus the exact one's own rounding, and the bound is
    reached to within a small factor (it is not loose)."""
    e = _residuals(np.random.default_rng(0), 20000, 1.0001 * GTSAM_LOGMAP_SMALL, 1e-2)
    M = gtsam_logmap_derivative(e)
    exact = se2.right_jacobian_inverse(e)
    bound = derivative_rounding(e, np.zeros(e.shape[0]))
    own = GAMMA * (np.abs(exact) + np.abs(e[:, :2]).max(axis=1)[:, None, None])
    excess = np.abs(M - exact) - bound - own
    assert excess.max() <= 0.0, f"beyond the bound by {excess.max():.3g}"
    ratio = (np.abs(M - exact)[:, :2, 2] / bound[:, :2, 2]).max()
    print(f"worst cancellation / bound: {ratio:.3f}")
    assert ratio > 0.05


def test_logmap_derivative_truncation_is_no_rounding() -> None:
    """Below 1e-5 GTSAM drops the O(a) terms: the truncation is beyond any rounding bound,
    so such a factor can only be named, never pass as agreeing."""
    e = _residuals(np.random.default_rng(1), 200, 1e-8, 0.99 * GTSAM_LOGMAP_SMALL)
    gap = np.abs(gtsam_logmap_derivative(e) - se2.right_jacobian_inverse(e))
    bound = derivative_rounding(e, np.zeros(e.shape[0]))
    assert np.all(gap[:, 0, 1] > 1e3 * (bound[:, 0, 1] + GAMMA * np.abs(e[:, 2])))


def test_branch_point_takes_either_branch() -> None:
    """At |a| = 1e-5 within its rounding either side may take either branch: the bound
    covers the difference of the two."""
    e = np.array([[0.06, -0.02, GTSAM_LOGMAP_SMALL], [0.06, -0.02, 2 * GTSAM_LOGMAP_SMALL]])
    bound = derivative_rounding(e, np.full(2, 1e-15))
    closed = e.copy()
    closed[0, 2] = np.nextafter(GTSAM_LOGMAP_SMALL, 1.0)
    both = np.abs(gtsam_logmap_derivative(closed[:1])[0]), np.abs(gtsam_logmap_derivative(e[:1])[0])
    gap = np.abs(gtsam_logmap_derivative(closed[:1]) - gtsam_logmap_derivative(e[:1]))[0]
    assert np.all(gap <= bound[0] + GAMMA * (both[0] + both[1]))
    assert bound[0, 0, 1] > 0
    assert bound[1, 0, 1] == 0  # far from the switch: no such term


def test_gtsam_logmap_residual_cancellation_is_within_its_bound() -> None:
    """GTSAM's BetweenFactorPose2 residual at tiny rotation errors against native's
    (cancellation-free) one: within ``residual_rounding`` plus the rounding of the poses,
    and beyond the latter alone (the term is needed)."""
    gtsam = pytest.importorskip("gtsam")
    rng = np.random.default_rng(2)
    k = 400
    p_i = np.column_stack([rng.uniform(-20, 20, (k, 2)), rng.uniform(-np.pi, np.pi, k)])
    z = np.column_stack([rng.uniform(-1, 1, (k, 2)), rng.uniform(-0.5, 0.5, k)])
    e_true = _residuals(rng, k, 1e-9, 1e-4) * np.array([1e-3, 1e-3, 1.0])
    p_j = se2.compose(p_i, se2.compose(z, se2.expmap(e_true)))
    ours = se2.logmap(se2.between(z, se2.between(p_i, p_j)))
    theirs = np.array(
        [
            gtsam.Pose2.Logmap(
                gtsam.Pose2(*z[n]).between(gtsam.Pose2(*p_i[n]).between(gtsam.Pose2(*p_j[n])))
            )
            for n in range(k)
        ]
    )
    plain = GAMMA * (np.abs(p_i).sum(axis=1) + np.abs(p_j).sum(axis=1) + np.abs(z).sum(axis=1))
    gap = np.abs(theirs - ours)[:, :2].max(axis=1)
    assert np.all(gap <= residual_rounding(ours)[:, 0] + plain)
    assert np.any(gap > plain), "no sample needed the cancellation term"


COURSE = ("sim_bearing_range", "sim_linear", "sim_linear_loop", "2d_linear_loop", "2d_nonlinear")
"""The simulated files of the checkout (``data/``), then the course's own."""


@pytest.fixture(scope="module", params=COURSE)
def course(request):  # type: ignore[no-untyped-def]
    from conftest import DATA_DIR, course_path

    from native.schema.dataset import load

    name = request.param
    path = DATA_DIR / f"{name}.npz" if name.startswith("sim_") else course_path(name)
    dataset = load(path)
    x0 = start_point(dataset)
    A, b = linearize(dataset, x0)
    return dataset, x0, scipy.sparse.csr_array(A), b


def _course_check(dataset, x0, A, b):  # type: ignore[no-untyped-def]
    blocks = slam_gtsam.linearize_factors(dataset, x0)
    return compare_linearization(A, b, blocks, rounding=rhs_rounding(dataset), state=x0)


def test_course_start_agrees_within_the_bound(course) -> None:  # type: ignore[no-untyped-def]
    dataset, x0, A, b = course
    check = _course_check(dataset, x0, A, b)
    print(check.pretty_str())
    assert check.passed, check.pretty_str()
    assert all(c.value <= 1.0 for c in check.criteria)


def test_course_sign_flip_on_one_factor_fails_that_factor(course) -> None:  # type: ignore[no-untyped-def]
    dataset, x0, A, b = course
    f = 1 + dataset.n_odometry + 3  # the fourth observation
    bad = A.copy()
    lo = bad.indptr[2 * f]
    bad.data[lo] = -bad.data[lo]
    check = _course_check(dataset, x0, bad, b)
    assert not check.passed
    assert check.n_mismatched == 1
    assert check.mismatches[0].index == 3


def test_course_information_scaled_on_one_factor_fails(course) -> None:  # type: ignore[no-untyped-def]
    """Σ⁻¹ of one odometry factor scaled by 1 + 1e-6 (its rows by the square root)."""
    dataset, x0, A, b = course
    f = 1 + 7
    scale = np.ones(A.shape[0])
    scale[2 * f : 2 * f + 2] = np.sqrt(1 + 1e-6)
    check = _course_check(dataset, x0, scipy.sparse.diags_array(scale) @ A, scale * b)
    assert not check.passed
    assert [(m.kind, m.index) for m in check.mismatches] == [("odometry", 7)]


def test_gtsam_dropped_entries_are_within_its_bound() -> None:
    """An entry GTSAM's sparseJacobian_ shows as 0 may be up to 1e-12: its side's bound."""
    A = np.array([[[1.0, 0.0]]])
    b = np.array([[0.5]])
    ours = fl.side_blocks(A + np.array([[[0.0, 1e-12]]]), b, np.zeros(1), np.zeros((1, 2)))
    theirs = fl.side_blocks(A, b, np.zeros(1), np.zeros((1, 2)), dropped=True)
    assert fl.compare_blocks(ours, theirs).within.all()
    plain = fl.side_blocks(A, b, np.zeros(1), np.zeros((1, 2)))
    assert not fl.compare_blocks(ours, plain).within.all()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["w10000.graph", "manhattan-sesync.g2o"])
def test_large_pose_graphs_agree_with_named_factors(name: str) -> None:
    fmt, ignore, _ = spec(name)
    graph = io.read(data_path(name), fmt, ignore_tags=ignore)
    start = initial_values(graph)
    check = linearization_check(graph, native_pose_graph_side(graph, start), start, Tolerances())
    print(check.pretty_str())
    assert check.passed, check.pretty_str()
    assert check.n_named > 0
