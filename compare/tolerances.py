"""How close two estimates must be to count as agreeing: the `Tolerances` record.

Every number here is a measured solver-to-solver spread times a safety margin, kept far
below the change that a real implementation fault makes (a wrong sign, a swapped index or
a missing prior moves the estimate by >= ~1e-4 m on every dataset we ship). Each field's
docstring says what was measured (every native solver against GTSAM, `compare.run_matrix`)
and the margin taken; rerun the measurement when a backend changes.

Shape and offset are judged separately (see `compare.checks.agreement`)::

    offset  o = a_r0 - b_r0                              translation between the estimates
    shape   s_i = (a_i - a_r0) - (b_i - b_r0)            everything but the gauge
    pass    |o| <= offset_abs
            max_i |s_i| <= shape_abs + shape_rel * extent,   extent = max_i |b_i - b_r0|

Pose graphs (`compare.checks.pose_graph`) are judged by the same fields: ``cost_rel``,
``shape_abs``/``shape_rel`` (positions after aligning at pose 0, headings, landmarks),
``linearization_rel`` (per factor, `compare.checks.pose_graph_linearization`),
``iteration_cost_rel`` and ``marginal_rel`` (`compare.checks.pose_graph_depth`). Where
GTSAM itself is the limit its difference passes only up to a fixed ceiling and is labelled
``GTSAM-limited`` in the table, never silently: ``Pose2::LogmapDerivative`` is approximate
for rotation errors below 1e-2 rad (`GTSAM_LIMITED_LINEARIZATION` = 1e-2 of a factor's
information, measured 7.8e-3 on w10000 at GTSAM's branch point 1e-5), which moves its
Gauss-Newton fixed point (`GTSAM_LIMITED_SHAPE` = 1e-4 m, measured 4.4e-5 m on w10000;
`GTSAM_LIMITED_COST` = 1e-8, measured 1.2e-10) and its steps
(`GTSAM_LIMITED_ITERATION` = 1e-3, measured 8.8e-5 after w10000's first iteration). Each
ceiling is granted only with evidence that GTSAM, not native, is off (GTSAM's error is no
lower at its estimate than at native's; native with GTSAM's own formula reproduces GTSAM's
blocks), and each is far below what a fault changes (docs/compare-pose-graphs.md).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

COST_FLOOR = 1.0
"""Costs below this are compared absolutely: the relative cost difference is
``|ca - cb| / max(|ca|, |cb|, COST_FLOOR)``. One unit of cost is one whitened measurement
at one standard deviation, so below it the relative difference stops meaning anything
(noise-free synthetic data has a cost of ~1e-20)."""


@dataclass(frozen=True)
class Tolerances:
    """Agreement tolerances between two estimates of the same problem.

    Absolute tolerances are in metres; relative ones are dimensionless. Override them in
    ``pyproject.toml`` (``[tool.slam-xcheck.tolerances]``) or on the command line
    (``--tol shape_abs=1e-6``); see `compare.config.load_tolerances`.
    """

    shape_abs: float = 1e-7
    """Largest allowed distance [m] between corresponding variables once each estimate's
    own pose 0 is subtracted (the gauge-free shape of the map). Measured (every native
    solver × every GTSAM configuration, course files and ``data/``): ≤ 1.2e-12 m for direct
    solves of the linear model, ≤ 2.8e-11 m for Gauss-Newton on bearing-range (GTSAM's soft
    heading hold), and up to 2.2e-9 m where GTSAM's Dogleg or LM stops on its error
    tolerance before the last digits settle (``sim_bearing_range``, Dogleg + sequential
    QR). 1e-7 m is 45x the worst of these and 1000x below the ~1e-4 m a fault causes."""

    shape_rel: float = 1e-10
    """Part of the shape tolerance that grows with the map: ``shape_rel * extent`` is added
    to `shape_abs`, where extent [m] is the largest distance of a variable from pose 0 in
    the reference. Rounding error in positions scales with their magnitude (a few ulp of a
    100 m coordinate is ~1e-14 m); 1e-10 per metre adds 1e-8 m on a 100 m map and 1e-9 m
    on the course's ~11 m ``2d_linear``."""

    offset_abs: float = 1e-5
    """Largest allowed translation [m] between the two estimates, measured at pose 0
    (``|a_r0 - b_r0|``; the shape criteria see everything else). Every factor but the unit
    prior sees only differences, so this direction has the smallest eigenvalue of AᵀA
    (cond(AᵀA) ~1e9 on 400k measurements). Measured: direct solves on the normal equations
    land ≤ 6.4e-9 m apart on the course ``2d_linear`` and ≤ 9.1e-9 m on ``data/`` while
    agreeing on the shape to 1e-12 (QR on A: ≤ 2.2e-9 m); GTSAM's Levenberg-Marquardt,
    whose damping λI swamps the tiny gauge eigenvalue, stops 1.5e-6 m off on
    ``2d_linear_loop`` (LM + METIS + QR). 1e-5 m covers that with a 6x margin and stays
    below a fault's ~1e-4 m."""

    cost_rel: float = 1e-10
    """Largest allowed relative difference of the final costs, ``|ca - cb| /
    max(|ca|, |cb|, COST_FLOOR)``. At the optimum the cost is flat (second order in the
    estimate's error), so agreeing estimates agree on it to rounding: measured ≤ 2.8e-15
    over every pair. 1e-10 leaves 3e4 of margin; a missing or mis-weighted factor changes
    the cost by far more."""

    linearization_rel: float = 1e-9
    """Largest allowed difference between one factor's information blocks AᵢᵀAᵢ, Aᵢᵀbᵢ from
    the two backends, relative to the factor's own scale (see `compare.checks.linearization`).
    Measured ≤ 1.4e-14: the blocks are invariant to the whitening square root, so only
    rounding separates them. 1e-9 allows for the bearing Jacobian's 1/r² at short range
    and is 1e7 below a sign or index fault (relative error ~1)."""

    iteration_cost_rel: float = 1e-6
    """Largest allowed relative difference (with `COST_FLOOR`) of the cost after each
    Gauss-Newton iteration when both runs start from the same point. Early iterates are far
    from the optimum where the cost is not flat, so rounding in the step shows at first
    order: measured ≤ 3.1e-9 (``sim_bearing_range``, GTSAM with METIS), start costs ≤ 2e-16.
    1e-6 is 300x that and still separates a fault, which changes the first iteration's
    cost by percent."""

    marginal_rel: float = 1e-6
    """Largest allowed difference between the 2×2 marginal covariance blocks of the two
    backends, relative to the largest entry of that block. The blocks carry the
    poorly-determined gauge (with the unit prior every variable's marginal is ~1 m² plus its
    local uncertainty), so rounding is amplified by cond(AᵀA): measured ≤ 1.4e-10 on the
    course files and 7.6e-9 on ``sim_linear_loop``. 1e-6 is 130x the worst; a covariance
    fault changes the local part by ≥ 1e-4 relative."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"tolerance {f.name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"tolerance {f.name} must be finite and >= 0, got {value!r}")
            object.__setattr__(self, f.name, float(value))

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The field names, in declaration order (the keys accepted in configs)."""
        return tuple(f.name for f in fields(cls))

    def with_overrides(self, overrides: dict[str, float]) -> Tolerances:
        """A copy with some fields replaced; unknown names raise ``ValueError``."""
        unknown = sorted(set(overrides) - set(self.names()))
        if unknown:
            raise ValueError(
                f"unknown tolerance {', '.join(unknown)}; known: {', '.join(self.names())}"
            )
        return replace(self, **overrides)

    def shape_tolerance(self, extent: float) -> float:
        """The shape tolerance [m] for a map whose variables lie within ``extent`` [m] of pose 0."""
        return self.shape_abs + self.shape_rel * extent

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form, one key per field."""
        return asdict(self)
