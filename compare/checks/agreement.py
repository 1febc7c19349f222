"""Do two estimates of the same problem agree? The rule, derived from the problem and the
arithmetic (`compare.checks.optimality`), the same for the course model and every pose
graph, for `compare`, `verify`, `homework` and the tests.

Both estimates are judged in one exact cost (`compare.problem.Problem`): ``a`` the judged
side, ``b`` the reference. With ``λ`` each one's Newton decrement, ``tau`` the resolution of
chi2 at it, and ``δ = a ⊖ b``::

    optimality             λ_a <= tau_a                   a is at the optimum, to what the
                                                          arithmetic resolves
    reference optimality   λ_b <= tau_b                   the same for b; beyond it b is
                                                          *named* as not optimal (the figure
                                                          printed) and the pair still agrees
                                                          when a is optimal and lower in chi2,
                                                          b's run converged by its own rule,
                                                          the separation is b's distance from
                                                          the optimum and that distance is
                                                          below one standard deviation
                                                          (`MATERIAL`)
    separation             s = ||A_b δ|| <= λ_a + λ_b + tau_b
                                                          one optimum between them: near it
                                                          ||A (x - x*)|| ~= λ(x), so two
                                                          estimates of one stationary point
                                                          lie within λ_a + λ_b of each other
                                                          (triangle inequality); two distinct
                                                          minima have λ ~ 0 and s >> 0
    cost (shown)           |chi2_a - chi2_b| against 2 λ_b s + s² + eps_a + eps_b, what
                                                          Gauss-Newton's model predicts:
                                                          chi2(b + δ) - chi2(b) = -2 gᵀδ +
                                                          ||A δ||² + (the residuals' own
                                                          curvature, the same order: not
                                                          judged), |gᵀδ| <= λ_b s
    reported cost          |chi2 a side reports - chi2 of the problem at its estimate|
                           <= 2 eps (each side)           the side minimized this problem's
                                                          cost, not another (a convention, a
                                                          weight): the problem's exact cost
                                                          is held against each backend's own

A reference is named only if the judged side's exact chi2 is no higher than its own (within
both roundings): a fault in the exact cost's Jacobian would make the judged side look optimal
and the reference not, but not lower in chi2; a fault in its residual would break the
``reported cost`` row of the reference, whose chi2 is GTSAM's own error function.

``s`` is in standard deviations of the estimate (the whitened metric): the gauge (the map's
rigid offset, held by a weak prior) and the shape are weighed by what the data say about
each, so no metre or radian tolerance is needed. Metres, radians and the relative chi2
difference are shown for people (``info`` rows); the verdict comes from the judged rows above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..problem import Estimate, Problem
from .criteria import (
    COST_FLOOR as COST_FLOOR,
)
from .criteria import (
    Check as Check,
)
from .criteria import (
    Criterion as Criterion,
)
from .criteria import (
    VariableDifference as VariableDifference,
)
from .criteria import (
    VariableKind as VariableKind,
)
from .criteria import (
    format_criteria as format_criteria,
)
from .criteria import (
    format_table as format_table,
)
from .criteria import (
    json_float as json_float,
)
from .criteria import (
    relative_cost_difference as relative_cost_difference,
)
from .criteria import variable_difference, worst_phrase
from .optimality import Linearized, Optimality, linearized


@dataclass(frozen=True)
class Agreement(Check):
    """The verdict of `agree`: the rule's rows, the figures behind them, and the figures for
    people (metres, radians)."""

    a_label: str
    """Label of the judged estimate (``native:qr_colamd``)."""
    b_label: str
    """Label of the reference."""
    criteria: tuple[Criterion, ...]
    """``optimality``, ``reference optimality``, ``separation``, ``reported cost`` (judged),
    ``cost`` (its Gauss-Newton prediction shown), then the
    figures for people: ``pose shape``, ``heading`` (SE(2) poses), ``landmark shape``,
    ``offset``, ``cost rel`` (``info``)."""
    optimality_a: Optimality
    """The judged estimate's decrement and resolution."""
    optimality_b: Optimality
    """The reference's."""
    separation: float
    """``s = ||A_b (a ⊖ b)||`` [σ]."""
    poses: VariableDifference
    """Raw pose position differences ``a_i - b_i`` [m]."""
    landmarks: VariableDifference
    """Raw landmark differences [m]."""
    pose_shape: VariableDifference
    """Pose position differences in each estimate's own pose-0 frame [m]."""
    landmark_shape: VariableDifference
    """Landmark differences in each estimate's own pose-0 frame [m]."""
    offset: tuple[float, float]
    """``a_r0 - b_r0`` (dx, dy) [m]: the gauge difference."""
    heading: float
    """Largest heading difference [rad] (0 for the course's positions)."""
    cost_a: float
    """The judged side's reported chi2."""
    cost_b: float
    """The reference's reported chi2."""
    problem: str = ""
    """`Problem.summary` of what was judged."""
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def named(self) -> tuple[Criterion, ...]:
        """Rows accepted beyond their tolerance: a reference named as not optimal."""
        return tuple(c for c in self.criteria if c.result == "named")

    def pretty_str(self) -> str:
        """A readable table: a header line, one row per criterion."""
        lines = self._header(f"DISAGREE ({len(self.failed)} failed)")
        lines += [f"  {n}" for n in self.notes]
        return "\n".join(lines)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form holding the same figures as `pretty_str`."""
        return {
            **self._json_head(),
            "optimality_a": self.optimality_a.to_json_dict(),
            "optimality_b": self.optimality_b.to_json_dict(),
            "separation": json_float(self.separation),
            "poses": self.poses.to_json_dict(),
            "landmarks": self.landmarks.to_json_dict(),
            "pose_shape": self.pose_shape.to_json_dict(),
            "landmark_shape": self.landmark_shape.to_json_dict(),
            "offset": [json_float(v) for v in self.offset],
            "heading": json_float(self.heading),
            "cost_a": json_float(self.cost_a),
            "cost_b": json_float(self.cost_b),
            "problem": self.problem,
            "notes": list(self.notes),
        }


MATERIAL = 1.0
"""A reference whose decrement reaches this [σ] is not named but fails: one standard
deviation of the estimate, the boundary of its 1σ confidence region along the step, is
where a shortfall becomes material to the data (below it the data cannot tell the reference
from the optimum at one sigma; above it they can)."""


class Judge:
    """The rule on one problem, each estimate linearized once however many pairs it is in."""

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        self._cache: dict[int, tuple[object, Linearized]] = {}

    def linearized(self, result: object) -> Linearized:
        """``result``'s exact system and optimality (kept while ``result`` lives here)."""
        key = id(result)
        if key not in self._cache:
            self._cache[key] = (result, linearized(self.problem, Estimate.of(result)))
        return self._cache[key][1]

    def optimality(self, result: object) -> Optimality:
        """``result``'s `Optimality` in the problem."""
        return self.linearized(result).optimality

    def separation(self, la: Linearized, lb: Linearized) -> float:
        """``s = ||A_b (a ⊖ b)||`` [σ] of two linearized estimates; NaN unless both finite."""
        ea, eb = la.estimate, lb.estimate
        if not (ea.finite and eb.finite):
            return math.nan
        return float(np.linalg.norm(lb.A @ self.problem.local(ea, eb)))

    def agree(self, a: object, b: object) -> Agreement:
        """Judge ``a`` against the reference ``b`` (module docstring)."""
        la, lb = self.linearized(a), self.linearized(b)
        ea, eb = la.estimate, lb.estimate
        s = self.separation(la, lb)
        cost_a = float(getattr(a, "cost", la.optimality.chi2))
        cost_b = float(getattr(b, "cost", lb.optimality.chi2))  # reported by each side
        converged = bool(getattr(b, "converged", True))
        rows = rule_rows(la.optimality, lb.optimality, s, converged, reported=(cost_a, cost_b))
        figures, people = _figures(self.problem, ea, eb, (cost_a, cost_b))
        return Agreement(
            a_label=ea.label,
            b_label=eb.label,
            criteria=(*rows, *people),
            optimality_a=la.optimality,
            optimality_b=lb.optimality,
            separation=s,
            cost_a=cost_a,
            cost_b=cost_b,
            problem=self.problem.summary(),
            **figures,
        )


def agree(a: object, b: object, problem: Problem) -> Agreement:
    """Compare estimate ``a`` against the reference ``b`` of ``problem``.

    Parameters
    ----------
    a, b : native.schema.dataset.Result or native.schema.pose_graph.PoseGraphEstimate
        Two estimates of the problem (anything with ``trajectory`` or ``poses``,
        ``landmarks``, and optionally ``label``, ``cost``, ``converged``).
    problem : compare.problem.Problem
        The problem both estimate (`compare.problem.course_problem`,
        `compare.problem.pose_graph_problem`).

    Returns
    -------
    Agreement
        ``passed`` when every judged row holds; ``pretty_str()`` is the table.

    Raises
    ------
    ValueError
        When an estimate does not fit the problem (one line).
    """
    return Judge(problem).agree(a, b)


def assert_agreement(a: object, b: object, problem: Problem) -> Agreement:
    """`agree`, raising ``AssertionError`` with the table when a judged row fails.

    Returns the `Agreement` when everything passes, so a test can print its figures.
    """
    agreement = agree(a, b, problem)
    if not agreement.passed:
        raise AssertionError("estimates disagree\n" + agreement.pretty_str())
    return agreement


def rule_rows(
    oa: Optimality,
    ob: Optimality,
    s: float,
    converged: bool,
    *,
    reported: tuple[float, float] | None = None,
    rounding: float = 0.0,
) -> tuple[Criterion, ...]:
    """The rule's rows (module docstring) for the judged side ``oa`` against the reference
    ``ob``, ``s`` apart, ``converged``: whether the reference's run converged by its own rule.

    ``reported``: each side's own chi2, for the ``reported cost`` row (None: no such row, an
    estimate read from a file reports none). ``rounding``: ``rho`` [σ], what the judged side's
    stored precision explains (`compare.verify`: the file's digits), added to its optimality
    tolerance and to the separation's."""
    tolerance_a = oa.resolution + rounding
    allowed = oa.decrement + ob.decrement + ob.resolution + rounding
    both = oa.chi2_rounding + ob.chi2_rounding
    lower = oa.chi2 <= ob.chi2 + both
    material = not ob.decrement < MATERIAL
    optimal_a = bool(oa.decrement <= tolerance_a)
    named = not ob.optimal and optimal_a and converged and s <= allowed and lower
    named = named and not material
    detail_b = ob.describe()
    if not ob.optimal and material:
        detail_b = (
            f"{ob.label} is {ob.decrement:.2e} σ from the exact optimum, at least one standard "
            f"deviation: material to the data; {ob.describe()}"
        )
    elif named:
        detail_b = (
            f"{ob.label} is not at the exact optimum (named), {oa.label} is: {ob.describe()}; "
            f"its chi2 is {ob.chi2 - oa.chi2:.2e} above"
        )
    elif not ob.optimal and not converged:
        detail_b = f"{ob.label} did not converge by its own rule; {ob.describe()}"
    widened = (
        f"; allowed τ + ρ = {oa.resolution:.2e} + {rounding:.2e} σ, ρ what the stored "
        "precision explains"
        if rounding
        else ""
    )
    rows = (
        Criterion("optimality", oa.decrement, tolerance_a, "σ", oa.describe() + widened),
        Criterion(
            "reference optimality",
            ob.decrement,
            ob.resolution,
            "σ",
            detail_b,
            accepted=True if named else None,
        ),
        Criterion(
            "separation",
            s,
            allowed,
            "σ",
            "||A (a ⊖ b)|| at the reference; allowed λ_a + λ_b + τ_b"
            + (" + ρ" if rounding else "")
            + f" = {oa.decrement:.2e} + {ob.decrement:.2e} + {ob.resolution:.2e}"
            + (f" + {rounding:.2e}" if rounding else "")
            + ": one optimum between them",
        ),
        Criterion(
            "cost",
            abs(oa.chi2 - ob.chi2),
            2 * ob.decrement * s + s**2 + both,
            "",
            f"exact chi2 {oa.chi2:.12g} vs {ob.chi2:.12g}; Gauss-Newton's model predicts at "
            "most 2 λ_b s + s² + both roundings (shown, not judged: the residuals' own "
            "curvature adds a term of the same order)",
            judged=False,
        ),
    )
    return rows if reported is None else (*rows, _reported_row(oa, ob, reported))


def _reported_row(oa: Optimality, ob: Optimality, reported: tuple[float, float]) -> Criterion:
    """Each side's own chi2 against the problem's at its estimate: a side that minimized
    another cost (another convention, a mis-weighted factor) reports another chi2. Both
    evaluations round within ``eps_chi2`` each (the same operations, in either backend)."""

    def ratio(pair: tuple[float, Optimality]) -> float:
        gap = abs(pair[0] - pair[1].chi2) / (2 * pair[1].chi2_rounding)
        return math.inf if math.isnan(gap) else gap

    r, o = max(zip(reported, (oa, ob), strict=True), key=ratio)
    return Criterion(
        "reported cost",
        abs(r - o.chi2) if math.isfinite(r) else math.nan,
        2 * o.chi2_rounding,
        "",
        f"{o.label} reports chi2 {r:.12g}, the problem's at its estimate is {o.chi2:.12g}; "
        "allowed: both evaluations' rounding",
    )


def _figures(
    problem: Problem, a: Estimate, b: Estimate, costs: tuple[float, float]
) -> tuple[dict[str, Any], tuple[Criterion, ...]]:
    """The figures for people: shape (each in its own pose-0 frame), heading, offset."""
    pa, pb = a.poses, b.poses
    if problem.poses.kind == "pose":
        from native.pose_graph import se2

        def frame(p: np.ndarray, x: np.ndarray) -> np.ndarray:
            return se2.transform_to(np.broadcast_to(p[0], (len(x), 3)), x)

        shape_a, shape_b = frame(pa, pa[:, :2]), frame(pb, pb[:, :2])
        lms_a, lms_b = frame(pa, a.landmarks), frame(pb, b.landmarks)
        dh = se2.wrap_angle(pa[:, 2] - pb[:, 2]) if len(pa) else np.zeros(0)
        heading = float(np.abs(dh).max()) if dh.size else 0.0
    else:
        shape_a, shape_b = pa - pa[:1], pb - pb[:1]
        lms_a, lms_b = a.landmarks - pa[:1], b.landmarks - pb[:1]
        heading = 0.0
    pose_shape = variable_difference("pose", shape_a - shape_b)
    landmark_shape = variable_difference("landmark", lms_a - lms_b)
    offset = (pa[0, :2] - pb[0, :2]) if len(pa) else np.zeros(2)
    figures: dict[str, Any] = {
        "poses": variable_difference("pose", pa[:, :2] - pb[:, :2]),
        "landmarks": variable_difference("landmark", a.landmarks - b.landmarks),
        "pose_shape": pose_shape,
        "landmark_shape": landmark_shape,
        "offset": (float(offset[0]), float(offset[1])),
        "heading": heading,
    }
    people = [
        Criterion("pose shape", pose_shape.max_abs, math.nan, "m", worst_phrase(pose_shape), False),
        Criterion(
            "landmark shape",
            landmark_shape.max_abs,
            math.nan,
            "m",
            worst_phrase(landmark_shape),
            False,
        ),
        Criterion("offset", float(np.hypot(*offset)), math.nan, "m", "pose 0 moved (gauge)", False),
        Criterion(
            "cost rel", relative_cost_difference(*costs), math.nan, "", "relative chi2", False
        ),
    ]
    if problem.poses.kind == "pose":
        people.insert(1, Criterion("heading", heading, math.nan, "rad", "largest", False))
    return figures, tuple(people)
