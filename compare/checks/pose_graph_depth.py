"""The deeper pose-graph checks of `compare.checks.pose_graph.compare_pose_graph`: the
per-factor linearization at the start (`compare.checks.pose_graph_linearization`), the cost
after every Gauss-Newton iteration, and the marginals of a sample of poses and landmarks.

Marginals are compared at one point, native's estimate, on both sides (native's
``(AᵀA)⁻¹`` blocks, `native_marginals`, against ``gtsam.Marginals``): the estimates are
judged by the other checks, and GTSAM's own estimate is GTSAM-limited up to 1e-4 m on
w10000, which would blur the covariance math. Native's Jacobian takes GTSAM's
``LogmapDerivative`` formula here (``derivative='gtsam'``): the exact one differs by
GTSAM's approximation, which the linearization check measures and labels; this check is of
the covariance computation.

Per-iteration costs: GTSAM's approximate ``LogmapDerivative`` changes its Gauss-Newton
steps slightly (the solver converges to the same optimum), so a relative cost difference
beyond ``iteration_cost_rel`` but within `GTSAM_LIMITED_ITERATION`, on a run whose estimate
passed GTSAM's own optimality test, is labelled GTSAM-limited.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from native.pose_graph.factors import Derivative, relative_pose
from native.pose_graph.linearization import linearize, whiten
from native.pose_graph.solver import PoseGraphSolverConfig, solve_pose_graph
from native.schema.pose_graph import PoseGraph, PoseGraphEstimate
from slam_gtsam.pose_graph import linearize_pose_graph, marginals_gtsam

from ..tolerances import Tolerances
from .iterations import compare_iterations
from .marginals import block_relative_error, spaced_ids
from .pose_graph_linearization import (
    PoseGraphLinearizationCheck,
    compare_pose_graph_linearization,
    gtsam_side,
    native_side,
    table_information,
)
from .solve_bounds import solve_bound

GTSAM_LIMITED_ITERATION = 1e-3
"""Largest relative cost difference after an iteration accepted as GTSAM's approximate
Jacobian (measured 8.8e-5 on w10000 after iteration 1, 3.6e-6 on manhattan-sesync); a fault
changes the first iteration's cost by percent and more."""

MARGINAL_POSES = 25
"""Default sample of poses (and of landmarks) whose marginals are compared, evenly spaced,
pose 0 included: a sample, not every pose (each is a few sparse solves per side)."""

Linearize = Callable[
    [np.ndarray, np.ndarray, Derivative], tuple[scipy.sparse.csr_array, np.ndarray]
]
"""``(poses, landmarks, derivative) -> (A, b)``: a side's whitened system at a point, the
gauge held at the start (`native.pose_graph.linearization.linearize`'s rows and columns)."""


@dataclass(frozen=True)
class PoseGraphSide:
    """The native side of a pose-graph comparison: native's own, or one with a fault
    (`compare.faults.pose_graph.faulty_side`)."""

    solve: Callable[[str, tuple[np.ndarray, np.ndarray]], PoseGraphEstimate]
    """``(method, (poses, landmarks)) -> estimate``: Gauss-Newton from that start."""
    linearize: Linearize
    """The linearization the solve uses."""
    information: dict[str, np.ndarray]
    """Per kind, the information matrices it whitens with."""
    fault: str | None = None
    """The injected fault's name, None for native's own code."""


def native_pose_graph_side(
    graph: PoseGraph,
    start: tuple[np.ndarray, np.ndarray],
    config: PoseGraphSolverConfig | None = None,
) -> PoseGraphSide:
    """Native's own pipeline as a `PoseGraphSide` (gauge held at ``start``): ``config``'s
    optimizer, budget and convention (default `PoseGraphSolverConfig`), each run's method."""
    base = PoseGraphSolverConfig() if config is None else config
    convention = base.convention

    def run(method: str, initial: tuple[np.ndarray, np.ndarray]) -> PoseGraphEstimate:
        return solve_pose_graph(graph, replace(base, method=method), initial=initial)

    def lin(
        poses: np.ndarray, landmarks: np.ndarray, derivative: Derivative
    ) -> tuple[scipy.sparse.csr_array, np.ndarray]:
        return linearize(whiten(graph, start[0], convention, derivative), poses, landmarks)

    return PoseGraphSide(run, lin, table_information(graph))


def linearization_check(
    graph: PoseGraph, side: PoseGraphSide, start: tuple[np.ndarray, np.ndarray], tol: Tolerances
) -> PoseGraphLinearizationCheck:
    """``side``'s per-factor linearization at ``start`` against GTSAM's own."""
    poses, landmarks = start
    reference = gtsam_side(linearize_pose_graph(graph, poses, landmarks), graph)
    derivatives: tuple[Derivative, ...] = ("exact", "gtsam")
    sides = [
        native_side(*side.linearize(poses, landmarks, d), graph, side.information)
        for d in derivatives
    ]
    rp = graph.relative_pose
    residual = relative_pose(poses[rp.i], poses[rp.j], rp.z, jacobians=False)[0]
    return compare_pose_graph_linearization(
        sides[0], reference, tol, gtsam_formula=sides[1], residual=residual
    )


@dataclass(frozen=True)
class Measured:
    """One measured figure of a deeper check, for the comparison's table."""

    name: str
    value: float
    tolerance: float
    passed: bool
    detail: str = ""


def iteration_figure(
    run: PoseGraphEstimate, reference: PoseGraphEstimate, tol: Tolerances, optimal: bool
) -> Measured:
    """The cost after every Gauss-Newton iteration both ran, same start (`compare_iterations`);
    ``optimal``: the run passed GTSAM's optimality test (module docstring)."""
    check = compare_iterations(run, reference, tol)  # type: ignore[arg-type]
    worst = max(check.relative, default=0.0)
    judged = len(check.relative) - 1
    where = (
        "all within tolerance"
        if check.first_divergence is None
        else f"parting at iteration {check.first_divergence}"
    )
    detail = f"{judged} iterations judged, {where}"
    passed = check.passed
    if not passed and optimal and worst <= GTSAM_LIMITED_ITERATION:
        passed, detail = True, f"GTSAM-limited; {detail}"
    return Measured("iterations", worst, tol.iteration_cost_rel, passed, detail)


def native_marginals(
    A: scipy.sparse.sparray,
    graph: PoseGraph,
    pose_ids: np.ndarray,
    landmark_ids: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Native's marginal covariances (p, 3, 3), (q, 2, 2) of the chosen variables: the
    diagonal blocks of ``(AᵀA)⁻¹`` of a side's whitened ``A`` at its estimate (pose 0's
    columns absent with a fixed gauge), as `native.pose_graph.marginals` computes them from
    native's own ``A``, but factorized by CHOLMOD (simplicial LDLᵀ, AMD) where scikit-sparse
    is installed: `native.pose_graph.marginals`' SuperLU takes 1.4 s on manhattan-sesync
    against 0.01 s (tests/test_agreement_pose_graph.py holds the two equal). SuperLU
    otherwise.
    """
    layout = graph.layout
    H = scipy.sparse.csc_array(A.T @ A)
    try:
        cholmod = importlib.import_module("sksparse.cholmod")
        solve = cholmod.cholesky(H, mode="simplicial", ordering_method="amd")
    except (ImportError, OSError):
        solve = scipy.sparse.linalg.splu(H, permc_spec="MMD_AT_PLUS_A").solve
    shift = layout.n_cols - H.shape[0]  # 3 with a fixed gauge: pose 0 is no column
    firsts = [(c, 3) for c in layout.pose_columns(pose_ids)]
    firsts += [(c, 2) for c in layout.landmark_columns(landmark_ids)]
    cols = [c - shift + k for c, w in firsts for k in range(w)]
    valid = [c for c in cols if c >= 0]
    rhs = np.zeros((H.shape[0], len(valid)), order="F")
    rhs[valid, np.arange(len(valid))] = 1.0
    X = np.asarray(solve(rhs)) if valid else rhs
    where = {c: n for n, c in enumerate(valid)}
    out = []
    for c, w in firsts:
        idx = [c - shift + k for k in range(w)]
        block = np.zeros((w, w))
        if idx[0] >= 0:
            block = X[np.ix_(idx, [where[i] for i in idx])]
        out.append(0.5 * (block + block.T))
    p = len(pose_ids)
    return (
        np.array(out[:p]).reshape(p, 3, 3),
        np.array(out[p:]).reshape(len(landmark_ids), 2, 2),
    )


def marginal_figures(
    graph: PoseGraph,
    run: PoseGraphEstimate,
    side: PoseGraphSide,
    count: int,
    tol: Tolerances | None = None,
) -> tuple[list[Measured], dict[str, np.ndarray]]:
    """Marginals of ``count`` spaced poses and landmarks at ``run``'s estimate, from
    ``side``'s ``A`` there against GTSAM's; the blocks (for the report's ellipses) by side.

    Each block is judged relative to GTSAM's covariance, ``||Σ_g^{-1/2} Σ_n Σ_g^{-1/2} -
    I||_2``, against ``2 mu`` from the rounding of a Cholesky of ``AᵀA``
    (`compare.checks.marginals`); ``tol`` is unused."""
    del tol
    pi = spaced_ids(graph.n_poses, count)
    li = spaced_ids(graph.n_landmarks, count)
    theirs = marginals_gtsam(graph, run.poses, run.landmarks, pi, li)
    figures, blocks = [], {"pose_ids": pi, "landmark_ids": li}
    blocks["gtsam_poses"], blocks["gtsam_landmarks"] = theirs
    A, _ = side.linearize(run.poses, run.landmarks, "gtsam")
    ours = native_marginals(A, graph, pi, li)
    blocks["native_poses"], blocks["native_landmarks"] = ours
    bound = solve_bound(A)
    limit = 2.0 * bound.relative
    for kind, a, b in zip(("pose", "landmark"), ours, theirs, strict=True):
        errors = block_relative_error(a, b)
        if errors.size == 0:
            continue
        nan = np.isnan(errors)
        k = int(np.flatnonzero(nan)[0]) if nan.any() else int(np.argmax(errors))
        ids = pi if kind == "pose" else li
        passed = bool(np.all(errors <= limit))
        detail = (
            f"relative to GTSAM's covariance, worst {kind} {int(ids[k])} ({ids.size} sampled); "
            f"tolerance 2 mu (both sides): {bound.describe()}"
        )
        figures.append(Measured(f"{kind} marginals", float(errors[k]), limit, passed, detail))
    return figures, blocks
