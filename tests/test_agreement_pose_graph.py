"""Agreement suite for planar pose graphs: native SE(2) Gauss-Newton against GTSAM's on the
public files and the gtsam wheel's examples, from the same start, judged by the agreement
rule (`compare.checks.agreement`: decrements, separation and costs in the exact cost, with
tolerances derived from floating-point bounds); the public reference chi2; our reader
against GTSAM's own loaders, factor by factor.

GTSAM 4.3's approximate ``Pose2::LogmapDerivative`` moves its Gauss-Newton fixed point off
the exact optimum (w10000: one more exact step would lower its chi2 by 2.9e-8, three times
chi2's rounding): the rule names GTSAM as the side that is not optimal, and the pair agrees
because native's estimate is optimal, lower in chi2, and the separation is GTSAM's distance
from it. No per-file table, no measured tolerance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from public_data import GTSAM_EXAMPLES, PUBLIC_FILES, data_path, spec

from compare.checks.agreement import Judge, assert_agreement
from compare.checks.optimality import GAMMA, optimality
from compare.checks.pose_graph import compare_pose_graph
from compare.checks.pose_graph_depth import (
    iteration_figure,
    linearization_check,
    marginal_figures,
    native_pose_graph_side,
)
from compare.problem import Estimate, Problem, pose_graph_problem
from compare.tolerances import Tolerances
from native import io
from native.pose_graph.solver import PoseGraphSolverConfig, solve_pose_graph
from slam_gtsam.pose_graph import (
    PoseGraphGtsamConfig,
    build_graph,
    compare_with_gtsam_loader,
    initial_values,
    loader_for,
    solve_pose_graph_gtsam,
    to_values,
)

GN_FILES = [n for n in (*PUBLIC_FILES, *GTSAM_EXAMPLES) if n != "victoria_park.txt"]
"""Files Gauss-Newton solves from the file's start (victoria_park needs LM, see docs/solvers.md)."""


def reference_tolerance(reference: float) -> float:
    """Half a unit in the last digit of a chi2 as printed in ../shared/data/public/README.md
    (``474.10371``: 5e-6): the printed value is the true one rounded."""
    digits = repr(reference).split(".")[1] if "." in repr(reference) else ""
    return 0.5 * 10.0 ** -len(digits)


_CACHE: dict[str, object] = {}


def solved(name: str):
    """``(graph, start, native GN, GTSAM GN)`` of a file, solved once per session."""
    if name not in _CACHE:
        fmt, ignore, _ = spec(name)
        graph = io.read(data_path(name), fmt, ignore_tags=ignore)
        start = initial_values(graph)
        native = solve_pose_graph(graph, initial=start)
        gtsam_ = solve_pose_graph_gtsam(graph, initial=start)
        _CACHE[name] = (graph, start, native, gtsam_)
    return _CACHE[name]


def problem_of(name: str) -> Problem:
    """The exact cost both backends minimize on a file, gauge prior at the common start."""
    graph, start, _, _ = solved(name)
    return pose_graph_problem(graph, start[0])


@pytest.mark.parametrize("name", GN_FILES)
def test_agreement_native_and_gtsam_gauss_newton(name: str) -> None:
    """The rule's verdict: native's estimate is optimal in the exact cost, GTSAM's is optimal
    or named (never native), the separation is what their decrements explain."""
    _, _, native, gtsam_ = solved(name)
    assert native.converged, native.notes
    verdict = assert_agreement(native, gtsam_, problem_of(name))
    print(verdict.pretty_str())
    assert verdict.criteria[0].result == "ok", "native itself must be optimal, never named"


@pytest.mark.parametrize("name", GN_FILES)
def test_agreement_native_optimum_is_gtsams_own_optimum(name: str) -> None:
    """GTSAM's own error function, an oracle independent of native's exact cost: no higher at
    native's estimate than at GTSAM's, within both chi2 roundings (the rule's bound)."""
    graph, start, native, gtsam_ = solved(name)
    fg = build_graph(graph, start[0])
    at_native = 2 * fg.error(to_values(graph, native.poses, native.landmarks))
    at_gtsam = 2 * fg.error(to_values(graph, gtsam_.poses, gtsam_.landmarks))
    problem = problem_of(name)
    ours = optimality(problem, Estimate.of(native))
    theirs = optimality(problem, Estimate.of(gtsam_))
    rounding = ours.chi2_rounding + theirs.chi2_rounding
    print(f"{name}: GTSAM's chi2 at native's {at_native:.13g}, at its own {at_gtsam:.13g}")
    assert at_native - at_gtsam <= rounding
    assert abs(at_native - ours.chi2) <= 2 * ours.chi2_rounding


@pytest.mark.parametrize("name", [n for n, s in PUBLIC_FILES.items() if s[2] is not None])
def test_agreement_reference_chi2(name: str) -> None:
    _, _, native, gtsam_ = solved(name)
    reference = spec(name)[2]
    assert reference is not None
    tol = reference_tolerance(reference)
    print(f"{name}: native {native.cost:.10g}, GTSAM {gtsam_.cost:.10g}, reference {reference}")
    np.testing.assert_allclose(native.cost, reference, rtol=0, atol=tol)
    np.testing.assert_allclose(gtsam_.cost, reference, rtol=0, atol=tol)


@pytest.mark.parametrize("optimizer", ["lm", "dogleg"])
@pytest.mark.parametrize("ordering", ["colamd", "metis", "natural"])
def test_agreement_every_gtsam_configuration(optimizer: str, ordering: str) -> None:
    name = "simulation-pose-landmark.g2o"
    graph, start, native, _ = solved(name)
    config = PoseGraphGtsamConfig(optimizer=optimizer, ordering=ordering)
    result = solve_pose_graph_gtsam(graph, config, initial=start)
    judge = Judge(problem_of(name))
    print(judge.agree(native, result).pretty_str())
    assert judge.agree(native, result).passed
    lm_native = solve_pose_graph(graph, PoseGraphSolverConfig(optimizer="lm"), initial=start)
    assert judge.agree(lm_native, result).passed


@pytest.mark.parametrize("name", [n for n in (*PUBLIC_FILES, *GTSAM_EXAMPLES)])
def test_agreement_reader_with_gtsam_loader(name: str) -> None:
    """Factor by factor against ``gtsam.readG2o`` / ``gtsam.load2D`` where they read the
    format as we do; GTSAM drops EDGE_SE2_XY lines silently, which the counts show."""
    fmt, ignore, _ = spec(name)
    graph = io.read(data_path(name), fmt, ignore_tags=ignore)
    if loader_for(graph) is None:
        pytest.skip(f"no GTSAM loader reads {fmt} as its format defines it")
    cmp = compare_with_gtsam_loader(graph)
    print(f"{name}: {cmp}")
    for kind, (ours, theirs) in cmp.counts.items():
        expected = 0 if kind == "landmark_xy" else ours
        assert theirs == expected, f"{kind}: ours {ours}, GTSAM's {theirs}"
    assert cmp.n_values[0] == cmp.n_values[1]
    # the rule's bound (compare.checks.pose_graph._loader_check): both evaluations' rounding,
    # amplified by the loader's conversion of each information matrix
    tables = [t for t in (graph.relative_pose, graph.landmark_xy, graph.bearing_range) if t.size]
    cond = max(float(np.linalg.cond(t.information).max()) for t in tables)
    assert max(cmp.max_error_difference.values(), default=0.0) <= 2 * GAMMA * cond
    # values read from the same digits, or chained by each reader from the same odometry
    # (where the file has no vertices): n compositions, each within gamma_32 of its magnitude
    poses, landmarks = initial_values(graph)
    scale = max(float(np.abs(poses).max()), float(np.abs(landmarks).max(initial=0.0)), 1.0)
    assert cmp.max_value_difference <= GAMMA * graph.n_poses * scale


def test_agreement_fixed_gauge() -> None:
    """g2o's convention of a fixed first vertex: native drops its columns, GTSAM holds it
    with NonlinearEqualityPose2; both leave it exactly where it was."""
    name = "simulation-pose-landmark.g2o"
    graph = io.read(data_path(name), gauge="fixed")
    native = solve_pose_graph(graph)
    gtsam_ = solve_pose_graph_gtsam(graph)
    assert graph.poses is not None
    np.testing.assert_array_equal(native.poses[0], graph.poses[0])
    np.testing.assert_array_max_ulp(gtsam_.poses[0], graph.poses[0], maxulp=1)
    print(assert_agreement(native, gtsam_, pose_graph_problem(graph, graph.poses)).pretty_str())
    reference = spec(name)[2]
    assert reference is not None
    np.testing.assert_allclose(native.cost, reference, rtol=0, atol=reference_tolerance(reference))


@pytest.mark.parametrize("name", ["simulation-pose-landmark.g2o", "example.graph", "w100.graph"])
def test_agreement_linearization_normal_equations(name: str) -> None:
    """Per-factor linearization, summed: ``A^T A`` and ``A^T b`` of native's whitened system
    against GTSAM's linearized graph (``GaussianFactorGraph.hessian`` in the natural =
    native column order) at the start; whitening square roots may differ, these may not.

    Shown with ``derivative='gtsam'`` (GTSAM 4.3's ``LogmapDerivative`` formula) and the
    exact one; judged factor by factor by the derived rule (`linearization_check`).
    """
    import gtsam

    from native.pose_graph.linearization import linearize, whiten

    fmt, ignore, _ = spec(name)
    graph = io.read(data_path(name), fmt, ignore_tags=ignore)
    poses, landmarks = initial_values(graph)
    fg = build_graph(graph, poses)
    ordering = gtsam.Ordering()
    for k in range(graph.n_poses + graph.n_landmarks):
        ordering.push_back(k)
    H, eta = fg.linearize(to_values(graph, poses, landmarks)).hessian(ordering)
    off_prior = np.ones(H.shape, dtype=bool)
    off_prior[:3, :3] = False  # the 1e12 gauge prior would dwarf every other entry
    gaps = {}
    for derivative in ("gtsam", "exact"):
        A, b = linearize(whiten(graph, poses, derivative=derivative), poses, landmarks)
        AtA = (A.T @ A).toarray()
        gaps[derivative] = (
            float(np.abs(AtA - H)[off_prior].max() / np.abs(H[off_prior]).max()),
            float(np.abs(A.T @ b - eta)[3:].max() / np.abs(eta[3:]).max()),
        )
    print(f"{name}: relative |A^T A - H|, |A^T b - eta| (shown): {gaps}")
    # judged factor by factor against each factor's rounding bound (the derived rule): every
    # factor agrees, or is named as GTSAM's approximate LogmapDerivative
    check = linearization_check(
        graph, native_pose_graph_side(graph, (poses, landmarks)), (poses, landmarks), Tolerances()
    )
    print(check.pretty_str())
    assert check.passed, check.pretty_str()


@pytest.mark.parametrize(
    "name", ["simulation-pose-landmark.g2o", "intel-freiburg.g2o", "example.graph"]
)
def test_agreement_per_iteration_cost(name: str) -> None:
    """Gauss-Newton step by step from GTSAM's iterates, both sides' steps within both sides'
    rounding of one Cholesky step (`compare.checks.iterations`, the derived rule)."""
    graph, start, native, gtsam_ = solved(name)
    side = native_pose_graph_side(graph, start)
    m = iteration_figure(native, gtsam_, graph=graph, side=side, start=start)
    print(f"{name}: {m.name} {m.value:.2e} <= {m.tolerance:.2e} ({m.detail})")
    assert math.isfinite(m.tolerance), m
    assert m.passed, m


def test_agreement_victoria_park_levenberg_marquardt() -> None:
    """victoria_park from chained odometry: Gauss-Newton's first step raises chi2 6x on both
    backends and does not converge; 30 LM iterations lower it on both (their optima are
    compared under ``--lm`` in tests/test_agreement_lm.py)."""
    graph = io.read(data_path("victoria_park.txt"), "gtsam")
    start = initial_values(graph)
    native = solve_pose_graph(
        graph, PoseGraphSolverConfig(optimizer="lm", max_iterations=30), initial=start
    )
    gtsam_ = solve_pose_graph_gtsam(
        graph, PoseGraphGtsamConfig(optimizer="lm", max_iterations=30), initial=start
    )
    print(
        f"victoria_park after 30 LM iterations: native {native.cost:.10g}, GTSAM {gtsam_.cost:.10g}"
    )
    # shown, not judged: the two LM schedules part within 30 iterations (rounding decides a
    # gain-ratio test), so their chi2 after 30 are two points of two paths; where the paths
    # agree they are judged step by step (`compare_pose_graph(..., optimizer="lm")`)
    assert native.cost < native.initial_cost
    assert gtsam_.cost < gtsam_.initial_cost
    gn = solve_pose_graph(graph, initial=start)
    assert not gn.converged
    assert any("raised the cost" in n for n in gn.notes)


@pytest.mark.parametrize(
    "name", ["simulation-pose-landmark.g2o", "example.graph", "intel-sesync.g2o"]
)
def test_agreement_marginals(name: str) -> None:
    """Marginal covariances at the native optimum, native against GTSAM's ``Marginals``, each
    block relative to GTSAM's own covariance against twice its componentwise rounding bound
    (`compare.checks.marginals`, the derived rule)."""
    graph, start, native, _ = solved(name)
    side = native_pose_graph_side(graph, start)
    figures, _ = marginal_figures(graph, native, side, 25, anchor=start[0])
    assert figures
    for m in figures:
        print(f"{name}: {m.name} {m.value:.2e} <= {m.tolerance:.2e}")
        assert m.passed, m


@pytest.mark.parametrize(
    "file", ["simulation-pose-landmark.g2o", "intel-sesync.g2o", "example.graph"]
)
def test_agreement_pose_graph_deeper_checks(file: str) -> None:
    fmt = "gtsam" if file.endswith(".graph") else None
    graph = io.read(data_path(file), fmt)
    result = compare_pose_graph(graph, Tolerances())
    print(result.table())
    print(result.timing_str())
    names = {c.name for c in result.checks}
    assert {"iterations", "pose marginals", "relative-pose"} <= names
    assert result.passed, result.table()
    assert {"linearization", "marginals", "iterations", "gtsam", "native"} <= set(result.timings)


@pytest.mark.parametrize("gauge", ["prior", "fixed"])
def test_agreement_compare_marginals_are_native_pose_graph_marginals(gauge: str) -> None:
    """compare's CHOLMOD path (`native_marginals`) computes what
    `native.pose_graph.marginals.marginal_covariances` (SuperLU) does."""
    from pose_graph_helpers import random_pose_graph

    from compare.checks.pose_graph_depth import native_marginals
    from native.pose_graph.linearization import whiten
    from native.pose_graph.marginals import marginal_covariances

    graph, _, _ = random_pose_graph(np.random.default_rng(5), gauge=gauge)  # type: ignore[arg-type]
    poses, landmarks = graph.poses, graph.landmarks
    assert poses is not None
    assert landmarks is not None
    from native.pose_graph.linearization import linearize

    wg = whiten(graph, poses)
    pick, lms = np.array([0, 3, 11]), np.array([0, 4])
    ours = native_marginals(linearize(wg, poses, landmarks)[0], graph, pick, lms)
    theirs = marginal_covariances(wg, poses, landmarks, pick, lms)
    for a, b in zip(ours, theirs, strict=True):
        print(f"{gauge}: max |CHOLMOD - SuperLU| {np.abs(a - b).max():.2e}")
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-15)
