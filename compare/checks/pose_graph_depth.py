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

Per-iteration costs (`iteration_figure`): at each of GTSAM's iterates both sides take one
step, native's with GTSAM's ``LogmapDerivative`` formula, the step GTSAM takes; the two must
agree to both sides' rounding of one step, plus the rounding of GTSAM's cancelling formula
as far as the two Jacobians differ (`formula_difference`) and of its ``Pose2`` retraction,
and chi2 to what their difference can change it by (`compare.checks.iterations`). The
exact derivative's steps differ by GTSAM's approximation: not a rounding matter, judged
where it ends, at the estimate, by the agreement rule (GTSAM named as not optimal).
Marginals are judged relative to the covariance, each block against twice its
componentwise rounding bound of a Cholesky of ``AᵀA`` plus the formula's rounding
(`compare.checks.marginals`, `compare.checks.solve_bounds`).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from native.pose_graph import se2
from native.pose_graph.factors import (
    GTSAM_LOGMAP_SMALL,
    Derivative,
    gtsam_logmap_derivative,
    relative_pose,
)
from native.pose_graph.initialization import initial_values
from native.pose_graph.linearization import WhitenedGraph, linearize, sqrt_information, whiten
from native.pose_graph.solver import PoseGraphSolverConfig, solve_pose_graph
from native.schema.pose_graph import PoseGraph, PoseGraphEstimate
from native.solvers.registry import solve
from slam_gtsam.pose_graph import (
    PoseGraphGtsamConfig,
    build_graph,
    linearize_pose_graph,
    marginals_gtsam,
    solve_pose_graph_gtsam,
    to_values,
)

from ..problem import Estimate, pose_graph_problem
from ..tolerances import Tolerances
from .agreement import relative_cost_difference
from .iterations import (
    TRIG_ULPS,
    judge_step,
    retraction_term,
    start_criterion,
    step_criteria,
)
from .marginals import block_relative_error, spaced_ids, worst_block
from .optimality import UNIT_ROUNDOFF
from .pose_graph_linearization import (
    PoseGraphLinearizationCheck,
    compare_pose_graph_linearization,
    gtsam_side,
    native_side,
    table_information,
)
from .solve_bounds import Conditioned, block_relative_bounds, conditioned

FORMULA_NOTE = (
    "sigma includes both evaluations' rounding of GTSAM's cancelling LogmapDerivative, as "
    "far as their Jacobians differ (formula_difference), and of its Pose2 retraction "
    "(retraction_term)"
)
"""What the iteration rows add for pose graphs."""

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

    whitened: dict[Derivative, WhitenedGraph] = {}  # square roots and A's pattern, once each

    def lin(
        poses: np.ndarray, landmarks: np.ndarray, derivative: Derivative
    ) -> tuple[scipy.sparse.csr_array, np.ndarray]:
        if derivative not in whitened:
            whitened[derivative] = whiten(graph, start[0], convention, derivative)
        return linearize(whitened[derivative], poses, landmarks)

    return PoseGraphSide(run, lin, table_information(graph))


def linearization_check(
    graph: PoseGraph, side: PoseGraphSide, start: tuple[np.ndarray, np.ndarray], tol: Tolerances
) -> PoseGraphLinearizationCheck:
    """``side``'s per-factor linearization at ``start`` against GTSAM's own (``tol`` unused:
    the bounds are derived, `compare.checks.factor_linearization`)."""
    poses, landmarks = start
    triplets = linearize_pose_graph(graph, poses, landmarks)
    reference = gtsam_side(triplets, graph, point=start)
    derivatives: tuple[Derivative, ...] = ("exact", "gtsam")
    sides = [
        native_side(
            *side.linearize(poses, landmarks, d),
            graph,
            side.information,
            point=start,
            gtsam_formula=d == "gtsam",
        )
        for d in derivatives
    ]
    return compare_pose_graph_linearization(sides[0], reference, tol, gtsam_formula=sides[1])


@dataclass(frozen=True)
class Measured:
    """One measured figure of a deeper check, for the comparison's table."""

    name: str
    value: float
    tolerance: float
    passed: bool
    detail: str = ""


def iteration_figure(
    run: PoseGraphEstimate,
    reference: PoseGraphEstimate,
    tol: Tolerances | None = None,
    optimal: bool = False,
    *,
    graph: PoseGraph | None = None,
    side: PoseGraphSide | None = None,
    start: tuple[np.ndarray, np.ndarray] | None = None,
    method: str = "cholmod",
    config: PoseGraphGtsamConfig | None = None,
    iterates: Sequence[tuple[np.ndarray, np.ndarray]] | None = None,
) -> Measured:
    """Both sides' step from each of GTSAM's iterates (`compare.checks.iterations`): GTSAM's
    read while it runs again from ``start``, native's by ``side``'s linearization with
    GTSAM's ``LogmapDerivative`` formula (the step GTSAM takes; the exact one differs by
    GTSAM's approximation, which the agreement rule names at the estimate) and ``method``.

    ``graph`` and ``side`` are needed to derive the tolerances (without them the figure is
    shown, not judged); ``start`` defaults to `initial_values`, ``config`` to GTSAM's
    Gauss-Newton for ``reference``'s iterations (Levenberg-Marquardt needs the comparison's
    own, and ``run``'s accepted steps' damping); ``iterates``: GTSAM's ``(poses,
    landmarks)`` after each of ``reference``'s iterations, kept while it was solved
    (`solve_pose_graph_gtsam`'s ``on_iterate``), else GTSAM runs again from ``start`` to give
    them; ``tol`` and ``optimal`` are unused.
    """
    del tol, optimal
    worst = max(_relative(run, reference), default=0.0)
    lm = any(r.damping is not None for r in run.trace)
    if graph is None or side is None or (lm and config is None):
        why = "not judged: graph, side (and for LM the GTSAM config) derive the tolerance"
        return Measured("iterations", worst, math.nan, True, why)
    start = initial_values(graph) if start is None else start
    problem = pose_graph_problem(graph, start[0])
    if config is None:
        config = PoseGraphGtsamConfig(max_iterations=max(1, len(reference.trace)))
    points = [Estimate(*start, "start")]
    theirs: list[tuple[Estimate, float]] = []

    def keep(k: int, poses: np.ndarray, landmarks: np.ndarray) -> None:
        est = Estimate(poses, landmarks, f"gtsam iterate {k}")
        points.append(est)
        theirs.append((est, float(2.0 * fg.error(to_values(graph, poses, landmarks)))))

    fg = build_graph(graph, start[0])
    if iterates is None:
        solve_pose_graph_gtsam(graph, config, initial=start, on_iterate=keep)
    else:
        for k, (poses, landmarks) in enumerate(iterates, start=1):
            keep(k, poses, landmarks)
    steps = []
    for k, reached in enumerate(theirs, start=1):
        damping = run.trace[k - 1].damping if lm and k <= len(run.trace) else None
        system, ours = _native_step(graph, side, points[k - 1], method, damping)
        x = points[k - 1]
        E_A = formula_difference(graph, x, start[0], system[0][: problem.n_rows])
        moved = retraction_term(problem, system[0], problem.local(ours[0], x))
        steps.append(judge_step(problem, k, x, system, ours, reached, moved, E_A))
    first = start_criterion(problem, points[0], run.initial_cost, reference.initial_cost)
    rows = (first, *step_criteria(steps, FORMULA_NOTE))
    bad = [c for c in rows if not c.passed]
    shown = max(rows, key=lambda c: c.value / c.tolerance if c.tolerance > 0 else math.inf)
    shown = bad[0] if bad else shown
    detail = "; ".join(f"{c.name} {c.value:.2e} <= {c.tolerance:.2e}: {c.detail}" for c in rows)
    own = f"native's own run (exact derivative): chi2 {run.cost:.10g}, GTSAM {reference.cost:.10g}"
    return Measured("iterations", shown.value, shown.tolerance, not bad, f"{detail}; {own}")


def _marginal_bounds(
    graph: PoseGraph,
    x: Estimate,
    A: scipy.sparse.sparray,
    pose_ids: np.ndarray,
    landmark_ids: np.ndarray,
    anchor: np.ndarray,
) -> tuple[Conditioned, np.ndarray, np.ndarray]:
    """``A``'s `Conditioned` and, per sampled block (poses, then landmarks), one side's
    rounding bound and the bound of GTSAM's formula's rounding (`block_relative_bounds`)."""
    c = conditioned(A)
    shift = graph.layout.n_cols - A.shape[1]  # 3 with a fixed gauge: pose 0 is no column
    columns = [c0 - shift + np.arange(3) for c0 in graph.layout.pose_columns(pose_ids)]
    columns += [c0 - shift + np.arange(2) for c0 in graph.layout.landmark_columns(landmark_ids)]
    columns = [cols if cols[0] >= 0 else cols[:0] for cols in columns]
    E_A = formula_difference(graph, x, anchor, A)
    rounding, formula = block_relative_bounds(c, columns, E_A)
    return c, rounding, formula


def _native_step(
    graph: PoseGraph,
    side: PoseGraphSide,
    x: Estimate,
    method: str,
    damping: float | None,
) -> tuple[tuple[scipy.sparse.csr_array, np.ndarray], tuple[Estimate, float]]:
    """``side``'s step from ``x`` with GTSAM's derivative formula (damped by ``damping``):
    the system it solved, and the point it reached with its chi2 there."""
    A, b = side.linearize(x.poses, x.landmarks, "gtsam")
    A = scipy.sparse.csr_array(A)
    if damping is not None:
        n = A.shape[1]
        eye = math.sqrt(damping) * scipy.sparse.eye_array(n, format="csr")
        A = scipy.sparse.csr_array(scipy.sparse.vstack([A, eye], format="csr"))
        b = np.concatenate([b, np.zeros(n)])
    delta = solve(A, b, method).x
    shift = graph.layout.n_cols - A.shape[1]  # 3 with a fixed gauge: pose 0 does not move
    d_poses, d_landmarks = graph.layout.split(np.concatenate([np.zeros(shift), delta]))
    poses, landmarks = se2.retract(x.poses, d_poses), x.landmarks + d_landmarks
    r = side.linearize(poses, landmarks, "gtsam")[1]
    return (A, b), (Estimate(poses, landmarks, "native step"), float(r @ r))


def logmap_derivative_rounding(
    graph: PoseGraph, poses: np.ndarray, n_cols: int
) -> scipy.sparse.csr_array:
    """``E_A (graph.n_rows, n_cols)``: an entrywise bound on how far two evaluations of the
    relative-pose Jacobians with GTSAM's ``LogmapDerivative`` formula (GTSAM's and native's
    ``derivative='gtsam'``) can differ by rounding at ``poses``; other rows are 0 (their
    rounding is `compare.checks.solve_bounds`' ``gamma_32``).

    The formula (`native.pose_graph.factors.gtsam_logmap_derivative`) cancels: with ``a``
    the rotation error, ``h = sin a / (2 (1 - cos a))`` has relative error
    ``eps_h <= 4u / (1 - cos a) + 6u`` (``cos`` and ``sin`` within `TRIG_ULPS` ulp, ``1 -
    cos a`` then exact by Sterbenz, one division), so per factor, for ``|a| >`` GTSAM's
    switch::

        M_00, M_11   |a h| (eps_h + u)
        M_02         |v1/a| u + |v1 h| (eps_h + u) + gamma_2 (|v1/a| + |v1 h| + |v2/2|)
        M_12         the same with v1, v2 exchanged
        |δA_k|       <= 2 |R_k| E_M |M⁻¹ J_k|      both evaluations; R_k the whitening,
                                                   M⁻¹ J_k the error pose's derivative

    (below the switch the entries are exact). The inputs' own rounding moves the entries
    by ``|v| |δa| / 12`` at most: second order, left out.
    """
    rp = graph.relative_pose
    rows0 = 3 if graph.gauge == "prior" and graph.n_poses else 0
    k = rp.size
    if k == 0:
        return scipy.sparse.csr_array((graph.n_rows, n_cols))
    e, J_i, J_j = relative_pose(poses[rp.i], poses[rp.j], rp.z, "gtsam", "gtsam")
    assert J_i is not None
    assert J_j is not None
    M = gtsam_logmap_derivative(e)
    E = _formula_rounding(e)
    R = np.abs(sqrt_information(rp))
    shift = graph.layout.n_cols - n_cols
    rows, cols, vals = [], [], []
    base = rows0 + 3 * np.arange(k)
    for pose, J in ((rp.i, J_i), (rp.j, J_j)):
        block = 2.0 * R @ E @ np.abs(np.linalg.solve(M, J))  # (k, 3, 3)
        first = 3 * pose - shift
        r = base[:, None, None] + np.arange(3)[None, :, None]
        c = first[:, None, None] + np.arange(3)[None, None, :]
        keep = np.broadcast_to(first[:, None, None] >= 0, block.shape)
        rows.append(np.broadcast_to(r, block.shape)[keep])
        cols.append(np.broadcast_to(c, block.shape)[keep])
        vals.append(block[keep])
    coo = scipy.sparse.coo_array(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(graph.n_rows, n_cols),
    )
    return scipy.sparse.csr_array(coo)


def formula_difference(
    graph: PoseGraph,
    x: Estimate,
    anchor: np.ndarray,
    A: scipy.sparse.sparray,
) -> scipy.sparse.csr_array:
    """The part of the two sides' Jacobians' difference at ``x`` that GTSAM's formula's
    rounding can explain: ``min(|A_gtsam - A|, E_A)`` entrywise, with GTSAM's own whitened
    Jacobian there (`slam_gtsam.pose_graph.linearize_pose_graph`, gauge held at ``anchor``)
    and `logmap_derivative_rounding`'s ``E_A``. Rounding that did not happen is not granted;
    a difference beyond ``E_A`` (a fault) is not explained."""
    n_rows, n_cols = A.shape[0], A.shape[1]
    E = logmap_derivative_rounding(graph, x.poses, n_cols)
    rows, cols, vals, _ = linearize_pose_graph(graph, x.poses, x.landmarks, anchor)
    skip_rows = 3 if graph.gauge == "fixed" and graph.n_poses else 0  # GTSAM's own gauge
    skip_cols = graph.layout.n_cols - n_cols
    keep = (rows >= skip_rows) & (cols >= skip_cols)
    theirs = scipy.sparse.coo_array(
        (vals[keep], (rows[keep] - skip_rows, cols[keep] - skip_cols)), shape=(n_rows, n_cols)
    )
    difference = abs(scipy.sparse.csr_array(theirs) - scipy.sparse.csr_array(A))
    return scipy.sparse.csr_array(E.minimum(difference[: E.shape[0]]))


def _formula_rounding(e: np.ndarray) -> np.ndarray:
    """``E_M (k, 3, 3)`` of `logmap_derivative_rounding` at residuals ``e (k, 3)``."""
    u = UNIT_ROUNDOFF
    alpha, v1, v2 = e[:, 2], e[:, 0], e[:, 1]
    big = np.abs(alpha) > GTSAM_LOGMAP_SMALL
    a = np.where(big, alpha, 1.0)
    h = 0.5 * np.sin(a) / (1.0 - np.cos(a))
    eps_h = TRIG_ULPS * u / (1.0 - np.cos(a)) + (TRIG_ULPS + 2) * u
    g2 = 2 * u / (1 - 2 * u)
    out = np.zeros((e.shape[0], 3, 3))
    diag = np.abs(a * h) * (eps_h + u)
    for row, (p, q) in enumerate(((v1, v2), (v2, v1))):
        t1, t2 = np.abs(p / a), np.abs(p * h)
        entry = t1 * u + t2 * (eps_h + u) + g2 * (t1 + t2 + 0.5 * np.abs(q))
        out[:, row, 2] = np.where(big, entry, 0.0)
        out[:, row, row] = np.where(big, diag, 0.0)
    return out


def _relative(run: PoseGraphEstimate, reference: PoseGraphEstimate) -> list[float]:
    """Relative cost differences of the two runs' own traces, for people."""
    a = [run.initial_cost, *(r.cost_after for r in run.trace)]
    b = [reference.initial_cost, *(r.cost_after for r in reference.trace)]
    return [relative_cost_difference(x, y) for x, y in zip(a, b, strict=False)]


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
    *,
    anchor: np.ndarray | None = None,
) -> tuple[list[Measured], dict[str, np.ndarray]]:
    """Marginals of ``count`` spaced poses and landmarks at ``run``'s estimate, from
    ``side``'s ``A`` there against GTSAM's; the blocks (for the report's ellipses) by side.

    Each block is judged relative to GTSAM's covariance, ``||Σ_g^{-1/2} Σ_n Σ_g^{-1/2} -
    I||_2``, against twice its componentwise bound from the rounding of a Cholesky of
    ``AᵀA`` plus the rounding of GTSAM's cancelling ``LogmapDerivative`` in ``A``
    (`compare.checks.marginals`, `formula_difference`); ``anchor`` is where ``side`` holds
    the gauge (default `initial_values`, as `compare.checks.pose_graph.compare_pose_graph`);
    ``tol`` is unused."""
    del tol
    anchor = initial_values(graph)[0] if anchor is None else anchor
    pi = spaced_ids(graph.n_poses, count)
    li = spaced_ids(graph.n_landmarks, count)
    theirs = marginals_gtsam(graph, run.poses, run.landmarks, pi, li)
    figures, blocks = [], {"pose_ids": pi, "landmark_ids": li}
    blocks["gtsam_poses"], blocks["gtsam_landmarks"] = theirs
    A, _ = side.linearize(run.poses, run.landmarks, "gtsam")
    ours = native_marginals(A, graph, pi, li)
    blocks["native_poses"], blocks["native_landmarks"] = ours
    at = Estimate(run.poses, run.landmarks, run.label)
    c, rounding, formula = _marginal_bounds(graph, at, A, pi, li, anchor)
    limits = 2.0 * rounding + formula
    p = pi.size
    for kind, a, b, limit, jac in zip(
        ("pose", "landmark"),
        ours,
        theirs,
        (limits[:p], limits[p:]),
        (formula[:p], formula[p:]),
        strict=True,
    ):
        errors = block_relative_error(a, b)
        if errors.size == 0:
            continue
        k = worst_block(errors, limit)
        ids = pi if kind == "pose" else li
        passed = bool(np.all(errors <= limit))
        detail = (
            f"relative to GTSAM's covariance, worst {kind} {int(ids[k])} ({ids.size} sampled) "
            "against its tolerance, 2 x its componentwise rounding bound (both sides; "
            f"block_relative_bounds, at most 2 mu = {2 * c.bound.relative:.1e}) plus both "
            "evaluations' rounding of GTSAM's cancelling LogmapDerivative, as far as their "
            f"Jacobians differ (formula_difference, {jac[k]:.1e} here); {c.bound.describe()}"
        )
        figures.append(
            Measured(f"{kind} marginals", float(errors[k]), float(limit[k]), passed, detail)
        )
    return figures, blocks
