"""Verify a pose-graph estimate against the optimum of the same problem.

The optimum is GTSAM's (Gauss-Newton, Levenberg-Marquardt where GN does not converge), in
the basin the problem's start leads to, reached along the native solver's path (`optimum`);
from the estimate itself when the estimate is not converged, which no reference can change
(`verify_pose_graph`); with ``convention='g2o'`` it is the native solver's in g2o's
residual, which no GTSAM factor has. Phases over a second say so on a `Progress`.

Everything at the estimate is gauge-free: the graph is taken with pose 0 fixed at the
estimate's own pose 0 (``gauge='fixed'``), so chi2 is the measurement factors' alone, the
same for any placement of the whole map, and the Gauss-Newton step moves every other pose.
The optimum, which has a pose 0 of its own, is moved rigidly onto the estimate's
(`in_gauge_of`) before the two are judged, so their separation does not count the gauge
(`compare.verify.verdict`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import scipy.sparse

from compare.checks.agreement import Judge
from compare.checks.optimality import Linearized
from compare.problem import Estimate, Problem, pose_graph_problem
from native.io.estimates import EstimateFile, MatchedEstimate, match, rounding_bound
from native.pose_graph import se2
from native.pose_graph.chordal import chordal_initialization
from native.pose_graph.factors import Convention
from native.pose_graph.initialization import initial_values
from native.pose_graph.linearization import linearize, whiten
from native.pose_graph.solver import Optimizer
from native.schema.pose_graph import PoseGraph, PoseGraphEstimate

from .differences import Align, Differences, differences
from .optimality import FirstOrder, file_rounding, first_order, tangent_D_coordinates
from .options import Initial
from .progress import SILENT, Progress
from .report import Precision, VerifyReport
from .verdict import Rule


@dataclass(frozen=True)
class PoseGraphVerifyConfig:
    """How an estimate is judged."""

    convention: Convention = "gtsam"
    """Residual of the relative-pose factors: GTSAM's Logmap, or g2o's ``(x, y, theta)``."""
    align: Align = "pose0"
    """Gauge fixing of the differences (`compare.verify.differences`)."""
    initial: Initial = "file"
    """Start of the optimum: the file's vertices (``file``) or ``chordal``."""
    max_iterations: int = 100
    """Iteration cap of the optimum's Gauss-Newton (the public files need 4-12 steps)."""
    lm_max_iterations: int = 1000
    """Iteration cap of the Levenberg-Marquardt fallback where Gauss-Newton fails: poor
    starts need hundreds (victoria_park: ~375)."""


def start_values(graph: PoseGraph, initial: Initial) -> tuple[np.ndarray, np.ndarray]:
    """The optimum's start: the file's vertices (else chained odometry), or chordal."""
    if initial == "chordal":
        return chordal_initialization(graph)
    return initial_values(graph)


def _cap(config: PoseGraphVerifyConfig, optimizer: str) -> int:
    return config.lm_max_iterations if optimizer == "lm" else config.max_iterations


Start = tuple[np.ndarray, np.ndarray]
"""Poses (n_poses, 3) and landmarks (n_landmarks, 2)."""


def _first_converged(
    solve: Callable[[Optimizer], PoseGraphEstimate], why: Callable[[PoseGraphEstimate], str]
) -> tuple[PoseGraphEstimate, list[str]]:
    """``solve('gn')``, then ``solve('lm')`` if it did not converge; a note (``why``) for
    each run that did not."""
    notes: list[str] = []
    optimizers: tuple[Optimizer, ...] = ("gn", "lm")
    for name in optimizers:
        run = solve(name)
        if run.converged:
            break
        notes.append(why(run))
    return run, notes


def _native_optimum(
    graph: PoseGraph,
    config: PoseGraphVerifyConfig,
    start: Start,
    where: str,
    progress: Progress,
) -> tuple[PoseGraphEstimate, list[str]]:
    """The native solver's optimum from ``start``: Gauss-Newton, then LM if GN fails."""
    from native.pose_graph.solver import PoseGraphSolverConfig, solve_pose_graph

    def solve(name: Optimizer) -> PoseGraphEstimate:
        solver = PoseGraphSolverConfig(
            optimizer=name, convention=config.convention, max_iterations=_cap(config, name)
        )
        with progress.phase(f"reference: native {name}/cholmod from {where}"):
            return solve_pose_graph(graph, solver, initial=start, on_iteration=progress.iteration)

    return _first_converged(
        solve, lambda run: f"{run.label} from {where} did not converge ({'; '.join(run.notes)})"
    )


def _gtsam_optimum(
    graph: PoseGraph,
    config: PoseGraphVerifyConfig,
    start: Start,
    where: str,
    progress: Progress,
) -> tuple[PoseGraphEstimate, list[str]]:
    """GTSAM's optimum from ``start``: Gauss-Newton, then LM if GN fails."""
    import slam_gtsam

    def solve(name: Optimizer) -> PoseGraphEstimate:
        gtsam_config = slam_gtsam.PoseGraphGtsamConfig(
            optimizer=name, max_iterations=_cap(config, name)
        )
        with progress.phase(f"reference: GTSAM {name} from {where}"):
            return slam_gtsam.solve_pose_graph_gtsam(
                graph,
                gtsam_config,
                initial=start,
                on_iterate=lambda k, *_: progress.iteration(k, None),
            )

    return _first_converged(
        solve, lambda run: f"{run.label} did not converge ({'; '.join(run.notes)})"
    )


def optimum(
    graph: PoseGraph,
    config: PoseGraphVerifyConfig,
    *,
    progress: Progress = SILENT,
    start: Start | None = None,
) -> tuple[PoseGraphEstimate, list[str]]:
    """The reference optimum and notes on how it was found.

    From the problem's start (``start`` None): the native solver's Gauss-Newton (LM where
    GN does not converge) finds the optimum that start leads to, and GTSAM's Gauss-Newton
    (LM where it fails) takes it from there to GTSAM's own optimum, in a few iterations
    instead of the whole path (victoria_park: 390 LM iterations in GTSAM, 84 s, against
    373 native ones, 12 s); where the native solver does not converge, GTSAM goes the whole
    way from the start. The reference is GTSAM's stationary point either way, in the basin
    the start leads Gauss-Newton (or LM) to. From a given ``start`` (an unconverged
    estimate, `verify_pose_graph`): GTSAM from there. With ``convention='g2o'``, which no
    GTSAM factor has, the native solver's optimum alone.
    """
    where = "the file's start" if start is None else "the estimate"
    if start is None:
        start = start_values(graph, config.initial)
    if config.convention == "g2o":
        run, notes = _native_optimum(graph, config, start, where, progress)
        notes.insert(0, "g2o's residual has no GTSAM factor: the optimum is the native solver's")
        return run, notes
    if where == "the estimate":
        return _gtsam_optimum(graph, config, start, where, progress)
    path, notes = _native_optimum(graph, config, start, where, progress)
    if not path.converged:
        more_notes = ["GTSAM goes the whole way from the file's start"]
        run, gtsam_notes = _gtsam_optimum(graph, config, start, where, progress)
        return run, [*notes, *more_notes, *gtsam_notes]
    run, gtsam_notes = _gtsam_optimum(
        graph, config, (path.poses, path.landmarks), f"{path.label}'s optimum", progress
    )
    notes.append(
        f"reference path: {path.label} from the file's start ({path.iterations} iterations), "
        f"then GTSAM from its optimum ({run.iterations} iterations)"
    )
    return run, [*notes, *gtsam_notes]


def verify_pose_graph(
    graph: PoseGraph,
    estimate: MatchedEstimate,
    config: PoseGraphVerifyConfig | None = None,
    *,
    reference: tuple[PoseGraphEstimate, list[str]] | None = None,
    label: str | None = None,
    progress: Progress = SILENT,
) -> VerifyReport:
    """Judge ``estimate`` (in ``graph``'s order, `native.io.estimates.match`).

    The estimate is linearized and factorized first (once: its decrement, the file's
    rounding). If it fails the rule's optimality row (``λ > tau + rho``) the verdict is
    *not converged* whatever the reference, so the reference starts from the estimate (the
    differences are then from the optimum nearest it); otherwise from the problem's start
    (`optimum`), which tells *optimal* from *stationary elsewhere*.

    Parameters
    ----------
    graph : PoseGraph
    estimate : MatchedEstimate
        Poses (n_poses, 3), landmarks (n_landmarks, 2), rounding (n_cols,).
    config : PoseGraphVerifyConfig, optional
    reference : (PoseGraphEstimate, notes), optional
        The `optimum`, when already computed (several estimates of one problem).
    label : str, optional
        How the report names the estimate; default its file.
    progress : Progress, optional
        Where phases over a second are said (`compare.verify.progress`; default silent).

    Returns
    -------
    VerifyReport
    """
    config = config or PoseGraphVerifyConfig()
    t0 = time.perf_counter()
    poses, landmarks = estimate.poses, estimate.landmarks
    est = Estimate(poses, landmarks, label or str(estimate.source.path))
    with progress.phase("linearizing and factorizing at the estimate"):
        problem, A_all = gauge_fixed_problem(graph, est, config.convention)
        judge = Judge(problem)
        le = judge.linearized(est)
        rho = file_rounding(A_all, tangent_D_coordinates(poses, len(landmarks)), estimate.rounding)
    t1 = time.perf_counter()
    best, notes = reference or _reference(graph, config, est, le, rho, progress)
    t2 = time.perf_counter()
    with progress.phase("linearizing and factorizing at the reference"):
        lo = judge.linearized(in_gauge_of(est, Estimate.of(best)))
        rule = Rule(le.optimality, lo.optimality, judge.separation(le, lo), rho, best.converged)
    diffs = differences(
        poses,
        landmarks,
        best.poses,
        best.landmarks,
        pose_ids=graph.pose_ids,
        landmark_ids=graph.landmark_ids,
        align=config.align,
    )
    t3 = time.perf_counter()
    timings = {"optimum": t2 - t1, "analysis": (t1 - t0) + (t3 - t2), "total": t3 - t0}
    return _report(graph, estimate, config, best, notes, first_order(le), rule, diffs, timings)


def _reference(
    graph: PoseGraph,
    config: PoseGraphVerifyConfig,
    est: Estimate,
    le: Linearized,
    rho: float,
    progress: Progress,
) -> tuple[PoseGraphEstimate, list[str]]:
    """The `optimum` from the problem's start, or from the estimate when it fails the rule's
    optimality row (``compare.checks.agreement.rule_rows``: ``λ_e <= tau_e + rho``)."""
    if bool(le.optimality.decrement <= le.optimality.resolution + rho):
        return optimum(graph, config, progress=progress)
    best, notes = optimum(graph, config, progress=progress, start=(est.poses, est.landmarks))
    first = (
        "the estimate is not converged, whatever the reference: the reference started from "
        "the estimate (its nearest optimum)"
    )
    return best, [first, *notes]


def _report(
    graph: PoseGraph,
    estimate: MatchedEstimate,
    config: PoseGraphVerifyConfig,
    best: PoseGraphEstimate,
    notes: list[str],
    fo: FirstOrder,
    rule: Rule,
    diffs: Differences,
    timings: dict[str, float],
) -> VerifyReport:
    """The `VerifyReport` of `verify_pose_graph`'s figures."""
    source = estimate.source
    return VerifyReport(
        problem=graph.name,
        estimate=rule.estimate.label,
        model="pose_graph",
        convention=config.convention,
        optimum=best.label,
        reference_converged=best.converged,
        chi2_estimate=fo.chi2,
        chi2_optimum=rule.optimum.chi2,
        first_order=fo,
        precision=Precision(
            significant_digits=source.significant_digits,
            full_precision=source.full_precision,
            rounding=rule.file_rounding,
        ),
        rule=rule,
        differences=diffs,
        notes=(
            *notes,
            "chi2 of the measurement factors (gauge-free; solve's chi2 adds pose 0's prior); "
            "the optimum moved rigidly onto the estimate's pose 0",
        ),
        timings=timings,
    )


def gauge_fixed_problem(
    graph: PoseGraph, estimate: Estimate, convention: Convention
) -> tuple[Problem, scipy.sparse.csr_array]:
    """``graph`` as a `Problem` with pose 0 fixed at each estimate's own pose 0 (no gauge
    rows, no pose-0 columns), and the measurement rows of the exact Jacobian at ``estimate``
    with every column, pose 0's too (n_rows, 3 n_poses + 2 n_landmarks), for
    `compare.verify.optimality.file_rounding`.

    One CSR structure and one linearization at the estimate serve both: the fixed system is
    the prior-gauge system (`native.pose_graph.linearization`: 3 prior rows, then the
    measurement rows; pose 0's 3 columns first) without its first 3 rows and columns.
    """
    base = pose_graph_problem(replace(graph, gauge="fixed"), estimate.poses, convention)
    full = whiten(replace(graph, gauge="prior"), estimate.poses, convention, "exact")
    A_est, b_est = linearize(full, estimate.poses, estimate.landmarks)

    def lin(e: Estimate) -> tuple[scipy.sparse.csr_array, np.ndarray]:
        same = e.poses is estimate.poses and e.landmarks is estimate.landmarks
        A, b = (A_est, b_est) if same else linearize(full, e.poses, e.landmarks)
        return scipy.sparse.csr_array(A[3:, 3:]), b[3:]

    return replace(base, linearize=lin), scipy.sparse.csr_array(A_est[3:])


def in_gauge_of(estimate: Estimate, other: Estimate) -> Estimate:
    """``other`` moved rigidly by ``T = e_0 o_0⁻¹`` (SE(2)), every pose and landmark, so that
    its pose 0 is the estimate's: the same point of the gauge-free cost, in the gauge the
    fixed problem judges both in."""
    T = se2.compose(estimate.poses[0], se2.inverse(other.poses[0]))
    poses = se2.compose(np.broadcast_to(T, other.poses.shape), other.poses)
    lms = se2.transform_from(np.broadcast_to(T, (*other.landmarks.shape[:1], 3)), other.landmarks)
    return Estimate(poses, lms, other.label)


def arrays_estimate(
    graph: PoseGraph, poses: np.ndarray, landmarks: np.ndarray | None = None
) -> MatchedEstimate:
    """A full-precision `MatchedEstimate` from arrays in ``graph``'s order."""
    poses = np.asarray(poses, dtype=float)
    lm = np.zeros((0, 2)) if landmarks is None else np.asarray(landmarks, dtype=float)
    source = EstimateFile(
        path=Path("<arrays>"),
        format="npz",
        pose_ids=graph.pose_ids,
        poses=poses,
        pose_lines=np.zeros(len(poses), dtype=np.int64),
        landmark_ids=graph.landmark_ids[: len(lm)],
        landmarks=lm,
        landmark_lines=np.zeros(len(lm), dtype=np.int64),
        significant_digits=None,
        pose_rounding=rounding_bound(poses, None),
        landmark_rounding=rounding_bound(lm, None),
    )
    return match(graph, source)
