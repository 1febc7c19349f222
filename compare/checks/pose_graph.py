"""Native against GTSAM on a planar pose graph: each native estimate judged against GTSAM's
by the agreement rule (`compare.checks.agreement`, in the exact cost of
`compare.problem.pose_graph_problem`), GTSAM's own error function at both estimates, and
GTSAM's own reading of the file.

GTSAM 4.3's Gauss-Newton uses an approximate ``Pose2::LogmapDerivative`` for small rotation
errors, so its fixed point is not the exact optimum: on w10000 one more exact step from it
would lower chi2 by 2.9e-8, 3x more than chi2's rounding resolves. The rule names GTSAM as
the side that is not optimal, with that figure, and the pair agrees when native's estimate
is optimal, lower in chi2 and the separation is GTSAM's distance from it — no ceiling.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np

from compare.tolerances import Tolerances
from native.pose_graph.factors import Convention
from native.pose_graph.initialization import initial_values
from native.pose_graph.solver import Optimizer, PoseGraphSolverConfig
from native.schema.pose_graph import PoseGraph, PoseGraphEstimate
from slam_gtsam.pose_graph import (
    LoaderComparison,
    PoseGraphGtsamConfig,
    build_graph,
    compare_with_gtsam_loader,
    loader_for,
    solve_pose_graph_gtsam,
    to_values,
)

from ..problem import pose_graph_problem
from .agreement import Judge
from .global_optimum import append_global
from .optimality import GAMMA
from .pose_graph_depth import (
    MARGINAL_POSES,
    Measured,
    PoseGraphSide,
    iteration_figure,
    linearization_check,
    marginal_figures,
    native_pose_graph_side,
)
from .pose_graph_linearization import (
    KIND_NAMES,
    NAMED_AS,
    KindLinearization,
    PoseGraphLinearizationCheck,
)

MARGINAL_MAX_COLS = 12_000
"""Graphs with more columns skip the marginals (one sparse LU of AᵀA per side: ~10 s on
w10000's 30,000 columns, more than the rest of the comparison)."""


@dataclass(frozen=True)
class PoseGraphCheck:
    """One check of one native run against the GTSAM reference."""

    run: str
    """Label of the native run."""
    name: str
    """The agreement rule's rows (``optimality``, ``reference optimality``, ``separation``,
    ``cost``, ``reported cost``; figures for people ``pose shape``, ``heading``,
    ``landmark shape``, ``offset``, ``cost rel``), ``GTSAM's error``, ``reader``, the deeper
    checks' rows, or, where Gauss-Newton raised the cost at the same step on both backends,
    ``cost before`` and ``divergence`` (the costs before and after that step) instead."""
    value: float
    """Measured figure (σ for the rule's decrement and separation, chi2 units for costs,
    m or rad for the figures for people)."""
    tolerance: float
    """Its tolerance (NaN for a figure that is not judged)."""
    passed: bool
    """Whether it holds (a reference *named* as not optimal passes, see the module
    docstring)."""
    detail: str = ""
    """What the tolerance was derived from, ``named``, or a remark."""
    judged: bool = True
    """False for a figure shown for people: it never decides the verdict."""


@dataclass(frozen=True, eq=False)
class PoseGraphComparison:
    """The outcome of `compare_pose_graph`."""

    graph: PoseGraph
    reference: PoseGraphEstimate
    """GTSAM Gauss-Newton, COLAMD, multifrontal Cholesky."""
    runs: tuple[PoseGraphEstimate, ...]
    """Native Gauss-Newton, one per linear solver."""
    checks: tuple[PoseGraphCheck, ...]
    loader: LoaderComparison | None = None
    """GTSAM's own reading of the file, where its loader reads the format as we do."""
    seconds: float = 0.0
    notes: tuple[str, ...] = field(default_factory=tuple)
    linearization: PoseGraphLinearizationCheck | None = None
    """The per-factor linearization at the start (None if not run)."""
    timings: dict[str, float] = field(default_factory=dict)
    """Seconds per phase: ``gtsam``, ``native``, ``estimates``, ``iterations``,
    ``marginals``, ``linearization``, ``reader``."""
    marginal_blocks: dict[str, np.ndarray] = field(default_factory=dict)
    """The sampled marginals (``pose_ids``, ``landmark_ids``, ``native_poses``,
    ``gtsam_poses``, ...), empty when not computed."""
    fault: str | None = None
    """The fault injected into the native side, if any."""
    certificate: Any = None
    """The `compare.certify.CertifyReport` behind the ``global`` row (None without one)."""

    @property
    def passed(self) -> bool:
        """Every check holds."""
        return all(c.passed for c in self.checks)

    @property
    def diagnosis(self) -> str:
        """One line: the factor kinds and blocks that differ, else where it differs."""
        return pose_graph_diagnosis(self)

    @property
    def diverged(self) -> bool:
        """Gauss-Newton raised the cost on both backends (`divergence` checks instead of the
        estimates'): the backends may agree, but neither estimate is a solution."""
        return any(c.name == "divergence" for c in self.checks)

    def table(self) -> str:
        """The checks as an aligned text table."""
        lines = [
            f"{self.graph.summary()}",
            f"  reference {self.reference.label}: "
            f"chi2 {self.reference.cost:.10g} ({self.reference.iterations} iterations)",
        ]
        for run in self.runs:
            lines.append(f"  {run.label}: chi2 {run.cost:.10g} ({run.iterations} iterations)")
        w = max([28, *(len(c.run) for c in self.checks)])
        n = max([15, *(len(c.name) for c in self.checks)])
        lines.append(f"  {'run':<{w}} {'check':<{n}} {'value':>10} {'tolerance':>10}  verdict")
        for c in self.checks:
            verdict = "info" if not c.judged else ("ok" if c.passed else "DISAGREE")
            verdict += f" ({c.detail})" if c.detail else ""
            tol = f"{c.tolerance:>10.1e}" if c.judged else f"{'-':>10}"
            lines.append(f"  {c.run:<{w}} {c.name:<{n}} {c.value:>10.2e} {tol}  {verdict}")
        lines += [f"  {n}" for n in self.notes]
        lines.append(f"  diagnosis: {self.diagnosis}")
        return "\n".join(lines)

    def timing_str(self) -> str:
        """Seconds per phase, one line (``--verbose``)."""
        phases = ", ".join(f"{k} {v:.2f} s" for k, v in self.timings.items())
        return f"  time: {phases}; total {self.seconds:.2f} s"

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "name": self.graph.name,
            "path": None if self.graph.path is None else str(self.graph.path),
            "format": self.graph.source_format,
            "n_poses": self.graph.n_poses,
            "n_landmarks": self.graph.n_landmarks,
            "n_factors": self.graph.n_factors,
            "passed": self.passed,
            "seconds": self.seconds,
            "reference": self.reference.to_json_dict(include_estimate=False),
            "runs": [r.to_json_dict(include_estimate=False) for r in self.runs],
            "checks": [c.__dict__ for c in self.checks],
            "notes": list(self.notes),
            "timings": dict(self.timings),
            "diagnosis": self.diagnosis,
            "fault": self.fault,
            "linearization": None
            if self.linearization is None
            else self.linearization.to_json_dict(),
        }


def compare_pose_graph(
    graph: PoseGraph,
    tol: Tolerances,
    methods: Sequence[str] = ("cholmod",),
    convention: Convention = "gtsam",
    *,
    native: PoseGraphSide | None = None,
    marginals: int = MARGINAL_POSES,
    linearization: bool = True,
    optimizer: Optimizer = "gn",
    max_iterations: int = PoseGraphSolverConfig.max_iterations,
    certify: bool | None = None,
) -> PoseGraphComparison:
    """Solve ``graph`` natively with each method and with GTSAM from one start; check.

    ``convention='g2o'`` solves the native side with g2o's residual: a different optimum,
    which these checks are expected to catch (they measure how far apart the two are).
    ``native`` replaces native's own pipeline (a fault, `compare.faults.pose_graph`);
    ``marginals`` is how many poses (and landmarks) have their marginals compared (0:
    none); ``linearization`` runs the per-factor check at the start (the marginals of a
    run that diverged on both backends are skipped). ``optimizer='lm'`` runs
    Levenberg-Marquardt on both sides, damped alike (`_lm_configs`);
    a note says whether their iterations follow the same path (`_schedule_note`).
    ``certify`` adds the ``global`` row (`global_check`; default: without a fault).
    """
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    start = initial_values(graph)
    notes_first = _marginal_notes(graph, marginals)
    native_config, gtsam_config = _lm_configs(optimizer, max_iterations)
    if native is None:
        side = native_pose_graph_side(graph, start, replace(native_config, convention=convention))
    else:
        side = native
    reference, iterates = _timed(timings, "gtsam", lambda: _reference(graph, gtsam_config, start))
    fg = build_graph(graph, start[0])
    at_gtsam = 2 * fg.error(to_values(graph, reference.poses, reference.landmarks))
    judge = Judge(pose_graph_problem(graph, start[0]))
    runs, checks, notes = [], [], [*graph.notes, *notes_first]
    blocks: dict[str, np.ndarray] = {}
    for method in methods:
        run = _timed(timings, "native", partial(side.solve, method, start))
        runs.append(run)
        if optimizer == "lm":
            notes.append(_schedule_note(run, reference, tol))
        step = _diverging_step(run)
        if step is not None and step == _diverging_step(reference):
            checks += _divergence_checks(run, reference, judge)
            notes.append(_divergence_note(run, reference))
            continue
        t = time.perf_counter()
        checks += _estimate_checks(graph, run, reference, fg, at_gtsam, judge)
        timings["estimates"] = timings.get("estimates", 0.0) + time.perf_counter() - t
        deep = _Deep(graph, side, start, gtsam_config, marginals, tol, timings, blocks, iterates)
        checks += _deep_checks(deep, run, reference, method, checks)
    lin = None
    if linearization:
        lin = _timed(timings, "linearization", lambda: linearization_check(graph, side, start, tol))
        checks += [
            PoseGraphCheck("linearization", c.name, c.value, c.tolerance, c.passed, _limited(k))
            for c, k in zip(lin.criteria, lin.kinds, strict=True)
        ]
    loader = _timed(timings, "reader", lambda: _loader_check(graph))
    if loader is not None:
        checks.append(loader[1])
    certificate = append_global(graph, runs, convention, timings, checks, certify, native is None)
    return PoseGraphComparison(
        graph=graph,
        reference=reference,
        runs=tuple(runs),
        checks=tuple(checks),
        loader=None if loader is None else loader[0],
        seconds=time.perf_counter() - t0,
        notes=tuple(dict.fromkeys(notes)),
        linearization=lin,
        timings=timings,
        marginal_blocks=blocks,
        fault=side.fault,
        certificate=certificate,
    )


def _reference(
    graph: PoseGraph, config: PoseGraphGtsamConfig, start: tuple[np.ndarray, np.ndarray]
) -> tuple[PoseGraphEstimate, list[tuple[np.ndarray, np.ndarray]]]:
    """GTSAM's solve from ``start``, and its iterates where the per-iteration steps will step
    from them (graphs up to `MARGINAL_MAX_COLS` columns)."""
    iterates: list[tuple[np.ndarray, np.ndarray]] = []

    def keep(_k: int, poses: np.ndarray, landmarks: np.ndarray) -> None:
        iterates.append((poses, landmarks))

    small = graph.layout.n_cols <= MARGINAL_MAX_COLS
    estimate = solve_pose_graph_gtsam(
        graph, config, initial=start, on_iterate=keep if small else None
    )
    return estimate, iterates


def _marginal_notes(graph: PoseGraph, marginals: int) -> list[str]:
    """Say so when a graph is too large for its marginals and per-iteration steps to be
    compared (each a factorization per side and iterate)."""
    if graph.layout.n_cols > MARGINAL_MAX_COLS:
        what = "marginals and per-iteration steps" if marginals > 0 else "per-iteration steps"
        return [f"{what} not compared: {graph.layout.n_cols} columns > {MARGINAL_MAX_COLS}"]
    return []


def _timed(timings: dict[str, float], phase: str, fn: Callable[[], Any]) -> Any:
    """``fn()``, its seconds added to ``timings[phase]``."""
    t = time.perf_counter()
    out = fn()
    timings[phase] = timings.get(phase, 0.0) + time.perf_counter() - t
    return out


def _limited(kind: KindLinearization) -> str:
    """``12 named: GTSAM's approximate LogmapDerivative (...)`` for a kind with named factors."""
    return f"{kind.n_named} named: {NAMED_AS}" if kind.passed and kind.n_named else ""


def _estimate_checks(
    graph: PoseGraph,
    run: PoseGraphEstimate,
    reference: PoseGraphEstimate,
    fg: Any,
    at_gtsam: float,
    judge: Judge,
) -> list[PoseGraphCheck]:
    """The agreement rule's rows of ``run`` against ``reference``, then GTSAM's own error
    function ``fg`` at native's estimate against ``at_gtsam``, its chi2 at its own: an oracle
    independent of native's exact cost (at native's optimum it is no higher than at GTSAM's,
    within both chi2 roundings)."""
    if not np.all(np.isfinite(run.poses)):
        note = run.notes[-1] if run.notes else "no estimate"
        return [PoseGraphCheck(run.label, "estimate", math.nan, 0.0, False, note)]
    verdict = judge.agree(run, reference)
    checks = [
        PoseGraphCheck(
            run.label,
            c.name,
            c.value,
            c.tolerance,
            c.passed,
            ("named: " if c.result == "named" else "") + (c.detail if c.judged else ""),
            c.judged,
        )
        for c in verdict.criteria
    ]
    at_native = 2 * fg.error(to_values(graph, run.poses, run.landmarks))
    rounding = verdict.optimality_a.chi2_rounding + verdict.optimality_b.chi2_rounding
    checks.append(
        PoseGraphCheck(
            run.label,
            "GTSAM's error",
            at_native - at_gtsam,
            rounding,
            bool(at_native - at_gtsam <= rounding),
            f"2 x GTSAM's graph.error at native's estimate minus at its own "
            f"({at_native:.12g} vs {at_gtsam:.12g}); allowed: both chi2 roundings",
        )
    )
    return checks


@dataclass(frozen=True, eq=False)
class _Deep:
    """What the deeper checks of one comparison share (`_deep_checks`)."""

    graph: PoseGraph
    side: PoseGraphSide
    start: tuple[np.ndarray, np.ndarray]
    gtsam_config: PoseGraphGtsamConfig
    marginals: int
    tol: Tolerances
    timings: dict[str, float]
    blocks: dict[str, np.ndarray]
    iterates: list[tuple[np.ndarray, np.ndarray]]
    """GTSAM's iterates, kept while the reference was solved."""


def _deep_checks(
    deep: _Deep,
    run: PoseGraphEstimate,
    reference: PoseGraphEstimate,
    method: str,
    done: Sequence[PoseGraphCheck],
) -> list[PoseGraphCheck]:
    """Per-iteration steps of a converging run from GTSAM's iterates (graphs up to
    `MARGINAL_MAX_COLS` columns: one step per iterate and side), and the marginals of a
    sample from the side's linearization (``done``: the checks so far)."""
    graph, timings = deep.graph, deep.timings
    small = graph.layout.n_cols <= MARGINAL_MAX_COLS
    out = []
    lm = any(r.damping is not None for r in run.trace)
    if lm:  # the paths are compared only where both damped alike (`_schedule_note` says)
        same, starts, theirs = _lm_schedules(run, reference)
        compared = same == len(starts) == len(theirs)
        run = _accepted(run)
    if run.trace and reference.trace and np.isfinite(run.cost) and (not lm or compared) and small:
        optimal = all(c.passed for c in done if c.name in ("optimality", "GTSAM's error"))
        config = deep.gtsam_config if lm else None

        def figure() -> Measured:
            return iteration_figure(
                run,
                reference,
                deep.tol,
                optimal,
                graph=graph,
                side=deep.side,
                start=deep.start,
                method=method,
                config=config,
                iterates=deep.iterates,
            )

        m = _timed(timings, "iterations", figure)
        out.append(
            PoseGraphCheck(
                run.label,
                m.name,
                m.value,
                m.tolerance,
                m.passed,
                m.detail,
                math.isfinite(m.tolerance),
            )
        )
    if deep.marginals > 0 and not deep.blocks and np.all(np.isfinite(run.poses)) and small:
        found, sample = _timed(
            timings,
            "marginals",
            lambda: marginal_figures(graph, run, deep.side, deep.marginals, deep.tol),
        )
        deep.blocks.update(sample)
        out += [
            PoseGraphCheck(run.label, m.name, m.value, m.tolerance, m.passed, m.detail)
            for m in found
        ]
    return out


def _loader_check(graph: PoseGraph) -> tuple[LoaderComparison, PoseGraphCheck] | None:
    """GTSAM's own reading of the file against ours, where its loader reads the format: each
    factor's error at the file's values, relative to ``max(1, |error|)``, may differ by the
    two evaluations' rounding, amplified by the loader's conversion of the information
    matrix (inverted and factorized again: its condition number), ``2 gamma_32 max_k
    cond(Omega_k)`` (`compare.checks.optimality`)."""
    if loader_for(graph) is None or graph.path is None:
        return None
    loader = compare_with_gtsam_loader(graph)
    worst = max(loader.max_error_difference.values(), default=0.0)
    dropped = {k: v for k, v in loader.counts.items() if v[0] != v[1]}
    tables = [t for t in (graph.relative_pose, graph.landmark_xy, graph.bearing_range) if t.size]
    cond = max((float(np.linalg.cond(t.information).max()) for t in tables), default=1.0)
    bound = 2 * GAMMA * cond
    detail = f"allowed 2 gamma_32 cond(Omega) = 2 x {GAMMA:.1e} x {cond:.2g}"
    if dropped:
        detail += f"; GTSAM's loader drops: {dropped}"
    check = PoseGraphCheck(
        loader.loader,
        "reader",
        worst,
        bound,
        worst <= bound and set(dropped) <= {"landmark_xy"},
        detail,
    )
    return loader, check


def _diverging_step(estimate: PoseGraphEstimate) -> int | None:
    """The Gauss-Newton step that raised the cost and ended ``estimate``'s run, if it ended
    so (unconverged, its last step not accepted); None otherwise."""
    trace = estimate.trace
    if estimate.converged or not trace or trace[-1].accepted or trace[-1].damping is not None:
        return None
    return trace[-1].iteration


def _divergence_checks(
    run: PoseGraphEstimate, reference: PoseGraphEstimate, judge: Judge
) -> list[PoseGraphCheck]:
    """Both backends' Gauss-Newton raised the cost at the same step: the cost before it (at
    native's estimate, which is that iterate) must agree to both sides' chi2 rounding there
    (`compare.checks.optimality`); the cost it reached is shown (the trial points differ by
    each side's step from an iterate far from any optimum); the estimates are not compared
    (native keeps the previous iterate, GTSAM returns the raised one)."""
    ours, theirs = run.trace[-1], reference.trace[-1]
    rounding = 2 * judge.optimality(run).chi2_rounding
    before = (
        math.inf
        if ours.cost_before is None or theirs.cost_before is None
        else abs(ours.cost_before - theirs.cost_before)
    )
    after = (
        math.inf
        if ours.trial_cost is None or theirs.trial_cost is None
        else abs(ours.trial_cost - theirs.trial_cost) / abs(theirs.trial_cost)
    )
    detail = "chi2 before the step on both sides; allowed: both sides' chi2 rounding there"
    return [
        PoseGraphCheck(run.label, "cost before", before, rounding, before <= rounding, detail),
        PoseGraphCheck(
            run.label, "divergence", after, math.nan, True, "relative; shown, not judged", False
        ),
    ]


def _divergence_note(run: PoseGraphEstimate, reference: PoseGraphEstimate) -> str:
    ours, theirs = run.trace[-1], reference.trace[-1]
    return (
        f"Gauss-Newton step {ours.iteration} raises chi2 on both backends "
        f"({ours.cost_before:.9g} -> native {ours.trial_cost:.9g}, GTSAM "
        f"{theirs.trial_cost:.9g}): the same step, and neither estimate is a solution; "
        "`slam-xcheck solve FILE --lm` runs Levenberg-Marquardt"
    )


def pose_graph_diagnosis(c: PoseGraphComparison) -> str:
    """`PoseGraphComparison.diagnosis`: the differing kinds and blocks first, as the course
    model's diagnosis, then the solve."""
    lin = c.linearization
    if c.passed:
        return "everything agrees" + (
            " — every factor kind agrees at the start point" if lin is not None else ""
        )
    if lin is not None and not lin.passed:
        bad = [k.summary() for k in lin.kinds if not k.passed]
        good = [k.kind for k in lin.kinds if k.passed]
        text = "; ".join(bad)
        if good:
            names = [KIND_NAMES[k] for k in good]
            both = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
            text += f" — the {both} factors agree"
        return text
    failed = sorted({f"{x.name}" for x in c.checks if not x.passed})
    if failed == ["global"]:
        row = next(x for x in c.checks if x.name == "global")
        return f"the backends agree, at a point that is not the global optimum: {row.detail}"
    where = "every factor agrees at the start point, so " if lin is not None else ""
    return f"{where}the difference arises in the solve: {', '.join(failed)} disagree"


def _lm_configs(
    optimizer: Optimizer, max_iterations: int
) -> tuple[PoseGraphSolverConfig, PoseGraphGtsamConfig]:
    """The native and GTSAM configurations of one comparison. For ``lm`` both damp alike:
    GTSAM's ``LevenbergMarquardtOptimizer`` gets the native lambda's start, floor and upper
    bound, and the native relative cost tolerance as its ``relativeErrorTol`` (both accept on
    the gain ratio with GTSAM's ``minModelFidelity``, both step lambda by 10)."""
    native = PoseGraphSolverConfig(optimizer=optimizer, max_iterations=max_iterations)
    if optimizer == "gn":
        return native, PoseGraphGtsamConfig(max_iterations=max_iterations)
    return native, PoseGraphGtsamConfig(
        optimizer="lm",
        max_iterations=max_iterations,
        relative_error_tol=native.cost_tolerance,
        lambda_initial=native.initial_damping,
        lambda_lower_bound=native.min_damping,
        lambda_upper_bound=native.max_damping,
    )


def _lm_schedules(
    run: PoseGraphEstimate, reference: PoseGraphEstimate
) -> tuple[int, list[float | None], list[float | None]]:
    """How many LM iterations start from the same lambda on both sides, and each side's
    lambda at the start of every iteration (native: its first try after each accepted step;
    GTSAM: before each ``iterate()``)."""
    starts = [run.trace[0].damping] if run.trace else []
    starts += [b.damping for a, b in itertools.pairwise(run.trace) if a.accepted]
    theirs = [r.damping for r in reference.trace]
    same = 0
    for a, b in zip(starts, theirs, strict=False):
        if a is None or b is None or not math.isclose(a, b, rel_tol=1e-9):
            break
        same += 1
    return same, starts, theirs


def _accepted(run: PoseGraphEstimate) -> PoseGraphEstimate:
    """``run`` with the LM trials it rejected left out of its trace: one record per
    iteration, as GTSAM's optimizer reports them."""
    return replace(run, trace=tuple(r for r in run.trace if r.accepted))


def _schedule_note(run: PoseGraphEstimate, reference: PoseGraphEstimate, tol: Tolerances) -> str:
    """Whether the two LM runs took the same schedule: lambda at the start of each iteration
    (native: its first try after each accepted step; GTSAM: before each ``iterate()``), and
    the chi2 after each iteration. Where the schedules part (rounding decides a gain-ratio
    test differently), the optima are compared, not the paths."""
    same, starts, theirs = _lm_schedules(run, reference)
    ours_cost = [r.cost_after for r in run.trace if r.accepted][:same]
    rel = [
        abs(a - b.cost_after) / max(abs(b.cost_after), 1e-300)
        for a, b in zip(ours_cost, reference.trace, strict=False)
    ]
    worst = f"; chi2 after each within {max(rel):.1e} relative" if rel else ""
    counts = f"native {len(starts)} iterations, GTSAM {len(theirs)}"
    if same == len(starts) == len(theirs):
        return (
            f"{run.label}: Levenberg-Marquardt schedules agree: the same lambda at each of the "
            f"{same} iterations{worst}"
        )
    return (
        f"{run.label}: Levenberg-Marquardt schedules differ from iteration {same + 1} "
        f"({counts}; the same lambda before{worst}): the optima are compared, not the paths"
    )
