"""Iteration-by-iteration check of two Gauss-Newton runs: the same step from the same point.

Two correct implementations of Gauss-Newton started at one point take the same step up to
rounding. Chained over a run, rounding differences are amplified by the iteration itself
(far from the optimum a step's sensitivity to its start point is not small), which no
bound derived here would cover; so the reference's iterates are the common points, and at
each one both sides take one step (`judge_step`)::

    x      the reference's iterate k-1 (x_0 the common start)
    y_a    the judged side's step from x (its own linearization and linear solver)
    y_b    the reference's iterate k
    s      = ||A_x ((y_a ⊖ x) - (y_b ⊖ x))||        the two steps' difference [σ]
    sigma  = 2 (max_{|v|<=w} ||H^{-1/2} v|| + max_{|v|<=|δg|} ||H^{-1/2} v|| + eps_r)
             + known differences of the two sides   both sides' rounding of one step, w
                                                    the componentwise bound of |δH d|
                                                    (`compare.checks.solve_bounds`); the
                                                    known differences are GTSAM's heading
                                                    hold and Pose2 retraction (course,
                                                    `heading_hold_bound`, `retraction_term`)
                                                    or its cancelling LogmapDerivative and
                                                    Pose2 retraction (pose graphs,
                                                    `compare.checks.pose_graph_depth`)
    step   s <= sigma
    cost   |chi2_a(y_a) - chi2_b(y_b)| <= 2 λ_b s' + s'² + eps_a + eps_b
                                                    s' = ||A_b (y_a ⊖ y_b)||, λ_b the
                                                    decrement at y_b, eps each cost's
                                                    rounding (`compare.checks.optimality`):
                                                    what the steps' difference can change
                                                    chi2 by (the agreement rule's cost row)
    start  |chi2_a(x_0) - chi2_b(x_0)| <= 2 eps(x_0)

``A_x`` is the judged side's system at ``x``, damped rows included for
Levenberg-Marquardt (``[A; sqrt(λ) I]``). Every tolerance is derived; none was measured. The
first ``k`` beyond either bound is where the two implementations part (``k = 0``: they do not
even agree on the cost function or the starting point).

Course runs (`compare_iterations`) take GTSAM's step from each of its own iterates by a
one-iteration GTSAM run (headings held at 0 there, as at the start); pose graphs
(`compare.checks.pose_graph_depth.iteration_figure`) read GTSAM's iterates while it runs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import scipy.sparse

import slam_gtsam
from native.course.linear_system import PriorWeight
from native.course.linearization import linearize as course_linearize
from native.schema.dataset import Dataset, Result
from native.solvers.gauss_newton import LinearizeFn
from native.solvers.registry import solve

from ..problem import Estimate, Problem, course_problem
from ..tolerances import Tolerances
from .agreement import Check, Criterion, json_float, relative_cost_difference
from .optimality import UNIT_ROUNDOFF, linearized, rounding, rounding_bounds
from .solve_bounds import conditioned, jacobian_term, step_bound

TRIG_ULPS = 4
"""Ulps within which ``cos`` and ``sin`` are taken to be computed, on either side: numpy's
AVX-512 double ``sin``/``cos`` come from SVML, whose stated maximum error is 4 ulp
(numpy/numpy#19478); glibc's, GTSAM's, are within 1. Near ``cos a ~ 1`` an ulp is ``u``."""

GTSAM_EXPMAP_SMALL = 1e-10
"""``Pose2::Expmap``'s switch [rad] to its small-angle form (GTSAM's source): above it the
translation is ``(v⊥ - R(w) v⊥) / w``, which cancels (`retraction_term`)."""

System = tuple[scipy.sparse.csr_array, np.ndarray]
"""A whitened ``(A, b)``: ``A dx ~= b`` is the step, ``||b||²`` the cost."""


@dataclass(frozen=True)
class StepJudgement:
    """One iteration: both sides' step from the reference's previous iterate."""

    iteration: int
    """``k``, 1-based."""
    cost_a: float
    """chi2 after the judged side's step."""
    cost_b: float
    """chi2 at the reference's iterate ``k``."""
    separation: float
    """``s`` [σ]: the two steps' difference in the judged side's metric at ``x``."""
    step_bound: float
    """``sigma`` [σ]: both sides' rounding of one step."""
    cost_tolerance: float
    """``2 λ_b s' + s'² + eps_a + eps_b``."""
    decrement: float
    """``λ_b`` [σ] at the reference's iterate."""
    kappa: float
    """The scaled condition number of ``A_xᵀA_x`` behind ``sigma``."""
    model: float = 0.0
    """The part of ``sigma`` [σ] that is a known difference of the two models, not rounding
    (the course's heading hold in GTSAM, `heading_hold_bound`)."""

    @property
    def difference(self) -> float:
        """``|chi2_a - chi2_b|`` (NaN when either is not finite)."""
        return abs(self.cost_a - self.cost_b)

    @property
    def passed(self) -> bool:
        """The step within its bound (the cost after it is shown against Gauss-Newton's
        prediction, not judged: the residuals' own curvature is of the same order, as for the
        agreement rule's ``cost``)."""
        return bool(self.separation <= self.step_bound)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "iteration": self.iteration,
            "cost_a": json_float(self.cost_a),
            "cost_b": json_float(self.cost_b),
            "separation": json_float(self.separation),
            "step_bound": json_float(self.step_bound),
            "cost_tolerance": json_float(self.cost_tolerance),
            "decrement": json_float(self.decrement),
            "kappa": json_float(self.kappa),
        }


@dataclass(frozen=True)
class IterationCheck(Check):
    """Cost after each iteration of two runs, and where they part."""

    a_label: str
    """Label of the first run (``native:gn/lu_colamd``)."""
    b_label: str
    """Label of the reference run (``gtsam:gn/colamd/multifrontal_cholesky``)."""
    costs_a: tuple[float, ...]
    """Cost at the start, then after each iteration, of the first run (its own run)."""
    costs_b: tuple[float, ...]
    """The same for the reference run."""
    relative: tuple[float, ...]
    """Relative cost difference of the judged steps, ``k = 0 .. n`` (0: the start), for
    people; the verdict is from `steps`."""
    first_divergence: int | None
    """The first ``k`` beyond a bound (0 = the start), None if none."""
    criteria: tuple[Criterion, ...]
    """Start cost, iteration steps, iteration costs."""
    steps: tuple[StepJudgement, ...] = field(default_factory=tuple)
    """Each judged iteration (empty when none could be judged)."""

    def pretty_str(self) -> str:
        """Criteria, then one line per judged iteration."""
        lines = self._header(f"DISAGREE from iteration {self.first_divergence}", "iterations")
        for j in self.steps:
            mark = "  <- first divergence" if j.iteration == self.first_divergence else ""
            lines.append(
                f"    iteration {j.iteration:2d}: {j.cost_a:>20.12g} {j.cost_b:>20.12g}  "
                f"|Δchi2| {j.difference:.2e} <= {j.cost_tolerance:.2e}, "
                f"step s {j.separation:.2e} <= {j.step_bound:.2e} σ{mark}"
            )
        return "\n".join(lines)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            **self._json_head(),
            "costs_a": [json_float(c) for c in self.costs_a],
            "costs_b": [json_float(c) for c in self.costs_b],
            "relative": [json_float(e) for e in self.relative],
            "first_divergence": self.first_divergence,
            "steps": [j.to_json_dict() for j in self.steps],
        }


def cost_history(result: Any) -> tuple[float, ...]:
    """Cost at the start, then after each iteration, from ``result.trace``.

    Raises
    ------
    ValueError
        When the result has no trace (a direct linear solve).
    """
    if not result.trace:
        raise ValueError(f"{result.label} has no iteration trace (a direct solve?)")
    return (float(result.trace[0].cost_before), *(float(r.cost_after) for r in result.trace))


def chi2_rounding(problem: Problem, estimate: Estimate) -> float:
    """``eps_chi2`` at ``estimate`` (`compare.checks.optimality`'s bound, without the
    decrement's factorization); NaN for a non-finite estimate."""
    if not estimate.finite:
        return math.nan
    A, b = problem.linearize(estimate)
    return rounding_bounds(problem, estimate, scipy.sparse.csr_array(A), b)[1]


def judge_step(
    problem: Problem,
    iteration: int,
    start: Estimate,
    system: System,
    ours: tuple[Estimate, float],
    theirs: tuple[Estimate, float],
    model: float = 0.0,
    jacobian_error: scipy.sparse.sparray | None = None,
) -> StepJudgement:
    """Both sides' step from ``start`` (module docstring).

    Parameters
    ----------
    problem : Problem
        The exact cost both are judged in.
    iteration : int
        ``k``.
    start : Estimate
        The common point ``x``.
    system : (A, b)
        The judged side's system at ``x`` that its step solved (damped rows included).
    ours, theirs : (Estimate, float)
        Each side's point after the step and its reported chi2 there.
    model : float
        A bound [σ] on the steps' difference from a known difference of the two sides
        (the course's heading hold, GTSAM's ``Pose2`` retraction), added to ``sigma``.
    jacobian_error : sparse array, shape (n_rows, n_cols), optional
        ``E_A``, an entrywise bound on the two sides' Jacobians' difference beyond
        ``gamma_32`` (`compare.checks.solve_bounds.jacobian_term`), added to ``sigma``.
    """
    nan = math.nan
    (y_a, cost_a), (y_b, cost_b) = ours, theirs
    if not (y_a.finite and y_b.finite and start.finite):
        return StepJudgement(iteration, cost_a, cost_b, nan, nan, nan, nan, nan)
    A, b = scipy.sparse.csr_array(system[0]), np.asarray(system[1], dtype=float)
    A_x, b_x = A[: problem.n_rows, :], b[: problem.n_rows]
    eps_r = float(np.linalg.norm(rounding(A_x, b_x, problem.state(start), problem.measured)))
    try:
        system_x = conditioned(A)
    except ValueError:
        return StepJudgement(iteration, cost_a, cost_b, nan, nan, nan, nan, nan)
    if jacobian_error is not None:
        model += jacobian_term(system_x, b, jacobian_error)
    sigma = 2.0 * step_bound(system_x, b, eps_r) + model
    s = float(np.linalg.norm(A_x @ (problem.local(y_a, start) - problem.local(y_b, start))))
    lin_b = linearized(problem, y_b)
    s_b = float(np.linalg.norm(lin_b.A @ problem.local(y_a, y_b)))
    lam = lin_b.optimality.decrement
    eps = chi2_rounding(problem, y_a) + lin_b.optimality.chi2_rounding
    tolerance = 2.0 * lam * s_b + s_b**2 + eps
    return StepJudgement(
        iteration, cost_a, cost_b, s, sigma, tolerance, lam, system_x.bound.kappa, model
    )


def start_criterion(problem: Problem, start: Estimate, cost_a: float, cost_b: float) -> Criterion:
    """``|chi2_a(x_0) - chi2_b(x_0)| <= 2 eps(x_0)``: the two agree on the cost function."""
    eps = 2.0 * chi2_rounding(problem, start)
    return Criterion(
        "start cost",
        abs(cost_a - cost_b),
        eps,
        "",
        f"{cost_a:.10g} vs {cost_b:.10g}; tolerance 2 eps_chi2 at the start (the rounding of "
        "each side's chi2, compare.checks.optimality)",
    )


def step_criteria(steps: Sequence[StepJudgement], note: str = "") -> tuple[Criterion, ...]:
    """``iteration steps`` and ``iteration costs``: each at its worst iteration (the largest
    figure over tolerance; a NaN is worst)."""
    if not steps:
        empty = f"none judged{'; ' + note if note else ''}"
        return (
            Criterion("iteration steps", 0.0, 0.0, "σ", empty),
            Criterion("iteration costs", 0.0, 0.0, "", empty, judged=False),
        )
    beyond = [j.iteration for j in steps if not j.passed]
    where = "all within their bounds" if not beyond else f"first beyond: iteration {beyond[0]}"
    tail = f"{len(steps)} iterations judged, {where}" + (f"; {note}" if note else "")
    s = _worst(steps, lambda j: (j.separation, j.step_bound))
    c = _worst(steps, lambda j: (j.difference, j.cost_tolerance))
    return (
        Criterion(
            "iteration steps",
            s.separation,
            s.step_bound,
            "σ",
            f"worst at iteration {s.iteration}: s = ||A (d_a - d_b)|| from the reference's "
            f"iterate; tolerance both sides' rounding of one Cholesky step (scaled cond "
            f"{s.kappa:.1e}, compare.checks.solve_bounds){_model(s)}; {tail}",
        ),
        Criterion(
            "iteration costs",
            c.difference,
            c.cost_tolerance,
            "",
            f"worst at iteration {c.iteration}: |Δchi2| after both steps against "
            f"Gauss-Newton's prediction 2 λ_b s' + s'² + eps_a + eps_b (λ_b {c.decrement:.2e} σ;"
            f" shown, not judged: the residuals' curvature is of the same order); {tail}",
            judged=False,
        ),
    )


def first_divergence(start: Criterion, steps: Sequence[StepJudgement]) -> int | None:
    """0 when the start costs disagree, else the first iteration beyond a bound, else None."""
    if not start.passed:
        return 0
    return next((j.iteration for j in steps if not j.passed), None)


def compare_iterations(
    a: Result,
    b: Result,
    tol: Tolerances | None = None,
    *,
    dataset: Dataset | None = None,
    prior: PriorWeight = "unit",
    initial: np.ndarray | None = None,
    config: slam_gtsam.GtsamConfig | None = None,
    linearize_fn: LinearizeFn | None = None,
) -> IterationCheck:
    """Judge a native Gauss-Newton run against GTSAM's, step by step (module docstring).

    Parameters
    ----------
    a, b : native.schema.dataset.Result
        Runs with a trace (native `gauss_newton`, GTSAM ``gn``); ``b`` is the reference.
    tol : Tolerances, optional
        Unused: every tolerance is derived.
    dataset : Dataset, optional
        The problem both ran on; without it nothing can be derived and the figures are
        shown unjudged.
    prior : {'unit', 'odom'}
        The prior weight of both runs.
    initial : ndarray, shape (n_cols,), optional
        The common start; default `compare.checks.matrix.start_point`'s (0 for a linear
        dataset, `native.course.initialization.initial_state` otherwise).
    config : slam_gtsam.GtsamConfig, optional
        ``b``'s configuration (default Gauss-Newton with ``prior``).
    linearize_fn : callable, optional
        ``a``'s linearization (a faulty one, `compare.faults`); default native's.

    Returns
    -------
    IterationCheck

    Raises
    ------
    ValueError
        When either result has no trace.
    """
    del tol
    costs_a, costs_b = cost_history(a), cost_history(b)
    if dataset is None or a.run.optimizer != "gn" or b.run.optimizer != "gn":
        return _unjudged(a, b, costs_a, costs_b)
    problem = course_problem(dataset, prior)
    lin = course_linearize if linearize_fn is None else linearize_fn
    x = _course_start(dataset) if initial is None else np.asarray(initial, dtype=float)
    gtsam_config = config or slam_gtsam.GtsamConfig(optimizer="gn", prior=prior)
    one = replace(gtsam_config, max_iterations=1)
    layout = dataset.layout
    start = Estimate(*layout.split(x), "start")
    start_row = start_criterion(problem, start, costs_a[0], costs_b[0])
    steps: list[StepJudgement] = []
    for k in range(1, len(costs_b)):
        A, rhs = lin(dataset, x, prior=prior)
        d = solve(A, rhs, a.run.solver).x
        y_a = x + d
        b_a = lin(dataset, y_a, prior=prior)[1]
        theirs = slam_gtsam.solve(dataset, one, initial=x)
        here = Estimate(*layout.split(x))
        ours = (Estimate(*layout.split(y_a), a.label), float(b_a @ b_a))
        reached = (Estimate(*layout.split(theirs.state), b.label), float(theirs.cost))
        model = 0.0
        if dataset.model == "bearing_range":
            after = float(np.linalg.norm(rhs - A @ d))
            model = heading_hold_bound(dataset, x, after, gtsam_config.heading_sigma)
            model += retraction_term(problem, A, d)
        steps.append(judge_step(problem, k, here, (A, rhs), ours, reached, model))
        x = theirs.state
    note = (
        f"sigma includes GTSAM's heading hold (σθ {gtsam_config.heading_sigma:g} rad, "
        "heading_hold_bound) and its Pose2 retraction (retraction_term)"
        if dataset.model == "bearing_range"
        else ""
    )
    return _check(a, b, costs_a, costs_b, start_row, steps, note)


def retraction_term(problem: Problem, A: scipy.sparse.sparray, d: np.ndarray) -> float:
    """How far [σ] GTSAM's ``Pose2`` retraction can put the translation of a step ``d``
    (n_cols,) from where it should be, by rounding: ``Pose2::Expmap`` forms ``(v⊥ - R(w)
    v⊥) / w``, which for a heading step ``|w|`` just above its switch `GTSAM_EXPMAP_SMALL`
    loses ``(TRIG_ULPS + 3) sqrt(2) u |v| / |w|`` (a rotation within `TRIG_ULPS` ulp, a
    subtraction, a division); below the switch it drops ``|w| |v| / 2``, less. So per pose
    ``|Δt_i| <= e |d_i|``, ``e = (TRIG_ULPS + 3) sqrt(2) u / GTSAM_EXPMAP_SMALL``, and::

        ||A Δ|| <= e || |A| w ||,   w = |d_i| on both translation columns of pose i

    ``d`` is in the problem's columns; poses and positions both (the course's robots are
    ``Pose2`` in GTSAM, `slam_gtsam.graph`)."""
    block = problem.poses
    width = block.width
    n = block.count - block.fixed
    if n <= 0:
        return 0.0
    first = block.first_column
    steps = np.asarray(d, dtype=float)[first : first + width * n].reshape(n, width)
    lengths = np.hypot(steps[:, 0], steps[:, 1])
    w = np.zeros(problem.n_cols)
    cols = first + width * np.arange(n)
    w[cols], w[cols + 1] = lengths, lengths
    e = (TRIG_ULPS + 3) * math.sqrt(2.0) * UNIT_ROUNDOFF / GTSAM_EXPMAP_SMALL
    return e * float(np.linalg.norm(abs(scipy.sparse.csr_array(A))[: problem.n_rows] @ w))


def heading_hold_bound(
    dataset: Dataset, x: np.ndarray, residual: float, heading_sigma: float
) -> float:
    """How far [σ] GTSAM's step from ``x`` (headings 0) can be from the course's, because its
    robots are ``Pose2`` whose headings a prior of ``heading_sigma`` holds at 0.

    GTSAM's system has heading columns ``A_θ`` (bearings, and the odometry translation
    measured in pose t's frame) and hold rows ``C``; eliminating the headings gives::

        d' - d = -H⁻¹ A_pᵀ A_θ N⁻¹ A_θᵀ (b - A_p d'),    N = A_θᵀA_θ + CᵀC >= σθ⁻² I
        ||A_p (d' - d)|| <= rho / (1 - rho) ||b - A_p d||    rho = `heading_hold_rho`

    ``residual`` is ``||b - A_p d||`` after the course's step; inf when rho >= 1 (the hold
    does not bound the step at all)."""
    rho = heading_hold_rho(dataset, x, heading_sigma)
    return rho / (1.0 - rho) * residual if rho < 1.0 else math.inf


def heading_hold_rho(dataset: Dataset, x: np.ndarray, heading_sigma: float) -> float:
    """``rho = σθ² ||A_θ||²``: GTSAM's heading hold against the course model at ``x``.

    ``A_θᵀA_θ`` is diagonal at headings 0 (each row holds one heading): pose i's entry is
    its bearings' ``(Σ_lm⁻¹)_bb`` plus ``||Σ_odom^{-1/2} (v_y, -v_x)||²`` for its odometry
    ``v = r[i+1] - r[i]`` (the derivative of ``R(θ_i)ᵀ v`` at 0). The same ``rho`` bounds
    GTSAM's covariance: eliminating the headings subtracts ``S = A_pᵀ A_θ N⁻¹ A_θᵀ A_p <=
    rho H`` (Loewner order), so each marginal block grows by a factor in ``[1, 1/(1 -
    rho)]``."""
    poses, _ = dataset.layout.split(np.asarray(x, dtype=float))
    info_lm = np.linalg.inv(dataset.sigma_landmark)
    info_odom = np.linalg.inv(dataset.sigma_odom)
    h = np.bincount(dataset.pose_idx, minlength=dataset.n_poses) * float(info_lm[0, 0])
    v = np.diff(poses, axis=0)
    turned = np.column_stack([v[:, 1], -v[:, 0]])
    h[:-1] += np.einsum("ki,ij,kj->k", turned, info_odom, turned)
    return heading_sigma**2 * float(h.max(initial=0.0))


def _check(
    a: Any,
    b: Any,
    costs_a: tuple[float, ...],
    costs_b: tuple[float, ...],
    start: Criterion,
    steps: Sequence[StepJudgement],
    note: str = "",
) -> IterationCheck:
    """The `IterationCheck` of judged steps."""
    relative = (
        relative_cost_difference(costs_a[0], costs_b[0]),
        *(relative_cost_difference(j.cost_a, j.cost_b) for j in steps),
    )
    return IterationCheck(
        a_label=a.label,
        b_label=b.label,
        costs_a=costs_a,
        costs_b=costs_b,
        relative=relative,
        first_divergence=first_divergence(start, steps),
        criteria=(start, *step_criteria(steps, note)),
        steps=tuple(steps),
    )


def _unjudged(
    a: Any, b: Any, costs_a: tuple[float, ...], costs_b: tuple[float, ...]
) -> IterationCheck:
    """The cost histories for people, judged by nothing: no problem to derive a bound from."""
    n = min(len(costs_a), len(costs_b))
    rel = tuple(relative_cost_difference(costs_a[k], costs_b[k]) for k in range(n))
    why = "not judged: no dataset given, so no tolerance can be derived"
    criteria = (
        Criterion("start cost", rel[0], math.nan, "", why, judged=False),
        Criterion("iteration costs", max(rel[1:], default=0.0), math.nan, "", why, judged=False),
    )
    return IterationCheck(a.label, b.label, costs_a, costs_b, rel, None, criteria)


def _course_start(dataset: Dataset) -> np.ndarray:
    """The matrix's common start: 0 (linear), `initial_state` (bearing-range)."""
    from native.course.initialization import initial_state

    return np.zeros(dataset.n_cols) if dataset.model == "linear" else initial_state(dataset)


def _model(j: StepJudgement) -> str:
    return f", of which {j.model:.2e} σ from the known differences named below" if j.model else ""


def _worst(
    steps: Sequence[StepJudgement], pair: Callable[[StepJudgement], tuple[float, float]]
) -> StepJudgement:
    """The step whose figure is largest against its tolerance (NaN first)."""

    def ratio(j: StepJudgement) -> float:
        value, limit = pair(j)
        if math.isnan(value) or math.isnan(limit):
            return math.inf
        return value / limit if limit > 0 else (math.inf if value > 0 else 0.0)

    return max(steps, key=ratio)
