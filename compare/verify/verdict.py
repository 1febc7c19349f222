"""The verdict on an estimate: optimal, stationary elsewhere, or not converged.

::

    tolerance = max(CHI2_RTOL * max(chi2*, 1), ROUNDING_FACTOR * rounding_chi2)
    optimal              |chi2 - chi2*| <= tolerance  and  predicted decrease <= tolerance
    not converged        predicted decrease > tolerance   (one more step lowers chi2)
    stationary elsewhere predicted decrease <= tolerance, |chi2 - chi2*| > tolerance
                         (a different local minimum, or a saddle)

``chi2*`` is the optimum's chi2 (GTSAM's, or the native solver's in g2o's convention),
``rounding_chi2`` the chi2 gap that rounding the optimum to the file's digits explains
(`compare.verify.optimality`).
"""

from __future__ import annotations

import math
from typing import Literal, get_args

Verdict = Literal["optimal", "stationary elsewhere", "not converged"]
"""What `judge` decides."""

VERDICTS: tuple[str, ...] = get_args(Verdict)

CHI2_RTOL = 1e-8
"""Relative chi2 gap (and predicted decrease) still called optimal for a full-precision
estimate. The optimum itself is converged to 1e-14 relative (GTSAM's ``relativeErrorTol`` as
`slam_gtsam.pose_graph.PoseGraphGtsamConfig` sets it) and independent solvers agree with it to
~1e-12 on the public files; a solver stopped by GTSAM's default ``relativeErrorTol = 1e-5``
may be left 1e-6 short, which is worth saying."""

ROUNDING_FACTOR = 10.0
"""Multiple of the expected rounding chi2 that rounding alone may produce: the chi2 increase
of a rounded optimum is a sum of many independent squared errors, within a few times its
expectation (at most 3x for one dominant coordinate)."""


def tolerance(chi2_optimum: float, rounding_chi2: float) -> float:
    """The chi2 gap and predicted decrease up to which an estimate is optimal."""
    return max(CHI2_RTOL * max(abs(chi2_optimum), 1.0), ROUNDING_FACTOR * rounding_chi2)


def judge(gap: float, predicted_decrease: float, tol: float) -> Verdict:
    """The verdict from the chi2 gap to the optimum, the predicted decrease and `tolerance`
    (a NaN decrease, no step at the estimate, counts as not stationary)."""
    if math.isnan(predicted_decrease) or predicted_decrease > tol:
        return "not converged"
    if abs(gap) <= tol:
        return "optimal"
    return "stationary elsewhere"
