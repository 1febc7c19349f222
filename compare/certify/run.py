"""``certify``: is an estimate of a planar graph the global optimum, and if not, a lower one.

1. The relaxed cost of the graph (`compare.certify.relaxation`) at the estimate, descended
   to its nearest stationary point (`compare.certify.local_search`), and that point's
   certificate (`compare.certify.certificate`).
2. Not certified: the staircase (`compare.certify.staircase`) climbs out and rounds back.
3. The certified (or last) relaxed point is moved onto the estimate's pose 0 and refined in
   the exact chi2 by native Levenberg-Marquardt; the estimate and that refinement are judged
   by the agreement rule (`compare.checks.agreement`).

Verdicts (`CertifyReport.verdict`) and exit codes::

    globally optimal   0  certified, and the estimate agrees with the certified point's
                          refinement in chi2 by the agreement rule
    certified          0  certified; the refinement is another stationary point of chi2,
                          no lower than the estimate (the relaxation's optimum and chi2's
                          differ on this graph: docs/certificate.md)
    not optimal        1  certified elsewhere: the certified point refines to a lower chi2
    not certified      1  the budget ended without a certified point; the line says
                          whether a lower chi2 was found
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from native.pose_graph.factors import Convention
from native.schema.pose_graph import PoseGraph, PoseGraphEstimate

from ..problem import Estimate
from ..verify.verdict import Rule
from .certificate import Certificate, certify_point
from .local_search import Stationary, descend
from .relaxation import Relaxation, relaxation
from .staircase import MAX_RANK, Escape, escape

Verdict = Literal["globally optimal", "certified", "not optimal", "not certified"]
"""What `certify_estimate` concludes (module docstring)."""

REFINE_ITERATIONS = 300
"""Most LM iterations of the exact refinement (the certified point is in the optimum's
basin, where LM needs a handful; a rounded uncertified point may need more)."""


@dataclass(frozen=True)
class CertifyConfig:
    """Options of `certify_estimate`."""

    convention: Convention = "gtsam"
    """Relative-pose residual of the exact chi2 the estimate is judged in."""
    max_rank: int = MAX_RANK
    """Highest rank of the staircase (the escape's budget)."""
    seed: int = 0
    """Seed of the eigensolver's start vectors."""


@dataclass(frozen=True, eq=False)
class CertifyReport:
    """What ``certify`` found (`compare.certify.report` prints it)."""

    problem: str
    """Graph name."""
    estimate: str
    """Where the estimate came from."""
    convention: str
    """Residual convention of the exact chi2."""
    n_poses: int
    """Poses."""
    n_landmarks: int
    """Landmarks."""
    stationary: Stationary
    """The relaxed stationary point nearest the estimate."""
    certificate: Certificate
    """Its certificate."""
    escape: Escape | None
    """The staircase, when the certificate failed."""
    refined: PoseGraphEstimate
    """The certified (or last) relaxed point refined in the exact chi2."""
    rule: Rule
    """The estimate judged against ``refined`` by the agreement rule, with the estimate
    file's rounding as its extra resolution (`compare.verify.verdict`)."""
    values: tuple[np.ndarray, np.ndarray] = field(repr=False)
    """The estimate's own poses (n_poses, 3) and landmarks (n_landmarks, 2)."""
    timings: dict[str, float] = field(default_factory=dict)
    """Seconds per phase: ``relaxation``, ``descent``, ``certificate``, ``escape``,
    ``refinement``, ``agreement``, ``total``; with ``--verbose`` also ``gauss_newton``: one
    native Gauss-Newton solve of the graph from its start, measured in the same run."""
    notes: tuple[str, ...] = ()
    """Remarks."""

    @property
    def chi2_estimate(self) -> float:
        """Exact chi2 of the estimate (measurement factors; gauge-free)."""
        return self.rule.estimate.chi2

    @property
    def chi2_refined(self) -> float:
        """Exact chi2 of `refined`."""
        return self.rule.optimum.chi2

    @property
    def verdict(self) -> Verdict:
        """Module docstring (`_verdict`)."""
        return _verdict(self.certificate, self.final_certificate, self.agrees, self.lower_found)

    @property
    def final_certificate(self) -> Certificate:
        """The certificate of the point that was refined."""
        return self.escape.certificate if self.escape is not None else self.certificate

    @property
    def agrees(self) -> bool:
        """The estimate is the refined certified point, by the rule (verify's ``optimal``)."""
        return self.rule.verdict == "optimal"

    @property
    def lower_found(self) -> bool:
        """The refinement is a lower chi2 than the estimate, beyond the agreement rule."""
        return not self.agrees and self.chi2_refined < self.chi2_estimate

    @property
    def best(self) -> tuple[np.ndarray, np.ndarray]:
        """Poses and landmarks of the lowest chi2 found (the estimate, unless lower found)."""
        if self.lower_found:
            return self.refined.poses, self.refined.landmarks
        return self.values

    @property
    def exit_code(self) -> int:
        """0 globally optimal or certified, 1 otherwise."""
        return 0 if self.verdict in ("globally optimal", "certified") else 1


def _verdict(start: Certificate, final: Certificate, agrees: bool, lower: bool) -> Verdict:
    """Module docstring: ``start`` certifies the estimate's own basin, ``final`` the point
    that was refined (the same one unless the escape ran)."""
    if final.certified and agrees:
        return "globally optimal"
    if final.certified and lower:
        return "not optimal"
    return "certified" if start.certified else "not certified"


def _refine(
    graph: PoseGraph, rel: Relaxation, U: np.ndarray, anchor: np.ndarray, config: CertifyConfig
) -> PoseGraphEstimate:
    """The rank-1 relaxed point ``U`` moved rigidly onto pose 0 of ``anchor (n_poses, 3)``
    and refined by native LM."""
    from native.pose_graph.solver import PoseGraphSolverConfig, solve_pose_graph

    from ..verify.pose_graph import in_gauge_of

    moved = in_gauge_of(Estimate(anchor, np.zeros((0, 2))), Estimate(*rel.poses_of(U[:, 0])))
    solver = PoseGraphSolverConfig(
        optimizer="lm", convention=config.convention, max_iterations=REFINE_ITERATIONS
    )
    return solve_pose_graph(graph, solver, initial=(moved.poses, moved.landmarks))


def certify_estimate(
    graph: PoseGraph,
    poses: np.ndarray,
    landmarks: np.ndarray,
    config: CertifyConfig | None = None,
    *,
    label: str = "estimate",
    rounding: np.ndarray | None = None,
    progress: Callable[[str], None] | None = None,
) -> CertifyReport:
    """Certify an estimate of ``graph``, escape if it is not, refine, judge.

    Parameters
    ----------
    graph : PoseGraph
        Relative-pose and landmark-in-frame factors only (`relaxation.not_applicable`).
    poses : ndarray, shape (n_poses, 3)
        The estimate [m, m, rad], in ``graph``'s order.
    landmarks : ndarray, shape (n_landmarks, 2)
        [m].
    config : CertifyConfig, optional
    label : str
        How the report names the estimate.
    rounding : ndarray, shape (3 n_poses + 2 n_landmarks,), optional
        The estimate file's rounding per coordinate
        (`native.io.estimates.MatchedEstimate.rounding`); None: full double precision.
    progress : callable, optional
        Called with one line as each phase starts (``certify`` prints them on stderr).

    Returns
    -------
    CertifyReport
    """
    config = config or CertifyConfig()
    say = progress or (lambda _: None)
    t = {"start": time.perf_counter()}
    rel = relaxation(graph)
    t["relaxation"] = time.perf_counter()
    say(f"descending the relaxed cost from the estimate ({graph.n_poses} poses)")
    st = descend(rel, rel.lift(poses, landmarks))
    t["descent"] = time.perf_counter()
    say(f"certificate of the stationary point ({st.steps} Newton steps)")
    cert = certify_point(rel, st.U, seed=config.seed)
    t["certificate"] = time.perf_counter()
    esc = None
    if not cert.certified:
        say(f"not certified (lambda_min {cert.lambda_min:.3g}): escaping")
        esc = escape(rel, st.U, cert, max_rank=config.max_rank, progress=say)
    t["escape"] = time.perf_counter()
    point = st.U if esc is None else esc.rounded.U
    say("refining the certified point in chi2 (native LM)")
    refined = _refine(graph, rel, point, np.asarray(poses, dtype=float), config)
    t["refinement"] = time.perf_counter()
    est = Estimate(np.asarray(poses, dtype=float), np.asarray(landmarks, dtype=float), label)
    rule = _judge(graph, est, refined, config.convention, rounding)
    t["agreement"] = time.perf_counter()
    return CertifyReport(
        problem=graph.name,
        estimate=label,
        convention=config.convention,
        n_poses=graph.n_poses,
        n_landmarks=graph.n_landmarks,
        stationary=st,
        certificate=cert,
        escape=esc,
        refined=refined,
        rule=rule,
        values=(est.poses, est.landmarks),
        timings=_phases(t),
        notes=_notes(st, esc),
    )


def _phases(t: dict[str, float]) -> dict[str, float]:
    """Seconds per phase from the clock readings at each phase's end."""
    names = ("relaxation", "descent", "certificate", "escape", "refinement", "agreement")
    out = {k: t[k] - t[p] for p, k in zip(("start", *names[:-1]), names, strict=True)}
    out["total"] = t["agreement"] - t["start"]
    return out


def _judge(
    graph: PoseGraph,
    est: Estimate,
    refined: PoseGraphEstimate,
    convention: Convention,
    rounding: np.ndarray | None,
) -> Rule:
    """The estimate against the refined certified point (moved onto the estimate's pose 0),
    by verify's rule with the file's rounding (`compare.verify.verdict.judged`)."""
    from ..verify.optimality import file_rounding, tangent_D_coordinates
    from ..verify.pose_graph import gauge_fixed_problem, in_gauge_of
    from ..verify.verdict import judged

    problem, A_all = gauge_fixed_problem(graph, est, convention)
    ref = in_gauge_of(est, Estimate(refined.poses, refined.landmarks, "certified point, refined"))
    C = tangent_D_coordinates(est.poses, len(est.landmarks))

    def resolution(_: object) -> float:
        if rounding is None:
            return 0.0
        return file_rounding(A_all, C, np.asarray(rounding, dtype=float))

    return judged(problem, est, ref, resolution, refined.converged)[1]


def _notes(st: Stationary, esc: Escape | None) -> tuple[str, ...]:
    notes = []
    if not st.converged:
        notes.append(
            f"the relaxed descent from the estimate stopped after {st.steps} steps above "
            "stationarity: the certificate's tolerance eta carries the distance"
        )
    if esc is not None and esc.budget_hit:
        notes.append(
            f"the staircase reached its budget (rank {esc.rungs[-1].rank if esc.rungs else 1}) "
            "without a certified rung: --max-rank raises it"
        )
    return tuple(notes)
