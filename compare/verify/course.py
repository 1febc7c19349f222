"""Verify a course-model estimate (the state ``x`` of a linear or bearing-range dataset).

The optimum is GTSAM's (`slam_gtsam.solve`: one elimination for the linear model,
Gauss-Newton for bearing-range, Levenberg-Marquardt where GN does not converge) with the
same prior weight on pose 0, judged by the rule in the course's exact cost
(`compare.problem.course_problem`: chi2 ``||b(x)||²``, prior included). The prior is kept, and
the optimum is not moved onto the estimate's pose 0: the prior is one of the course's
factors (the cost a student is asked to minimize holds pose 0 at the origin with it), so the
optimum is unique, has no gauge, and an estimate whose pose 0 sits elsewhere is not at it.
The course's variables are positions: the file's coordinates are the tangent (``C = I``).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from compare.checks.optimality import Linearized
from compare.problem import Estimate, course_problem
from native.course.linear_system import PriorWeight
from native.io.estimates import FULL_PRECISION_DIGITS
from native.schema.dataset import Dataset, Result

from .differences import Align, differences
from .optimality import file_rounding, first_order, tangent_D_coordinates
from .report import Precision, VerifyReport
from .verdict import judged

if TYPE_CHECKING:
    from slam_gtsam.config import Optimizer


def course_optimum(dataset: Dataset, prior: PriorWeight) -> tuple[Result, list[str]]:
    """GTSAM's optimum of ``dataset`` and notes (GN, then LM if GN fails)."""
    import slam_gtsam

    notes: list[str] = []
    optimizers: list[Optimizer | None] = [None] if dataset.model == "linear" else ["gn", "lm"]
    for name in optimizers:
        config = slam_gtsam.GtsamConfig(optimizer=name, prior=prior, factor=False)
        result = slam_gtsam.solve(dataset, config)
        if result.converged:
            break
        notes.append(f"{result.label} did not converge")
    return result, notes


def verify_course(
    dataset: Dataset,
    x: np.ndarray,
    rounding: np.ndarray,
    *,
    prior: PriorWeight = "unit",
    align: Align = "pose0",
    digits: int | None = None,
    label: str = "<arrays>",
    reference: tuple[Result, list[str]] | None = None,
) -> VerifyReport:
    """Judge the state ``x (n_cols,)`` with per-entry ``rounding (n_cols,)``.

    ``digits`` is the file's significant digits (None: full double precision);
    ``reference`` the `course_optimum` when already computed.
    """
    t0 = time.perf_counter()
    best, notes = reference if reference is not None else course_optimum(dataset, prior)
    t1 = time.perf_counter()
    x = np.asarray(x, dtype=float).reshape(-1)
    traj, landmarks = dataset.layout.split(x)
    problem = course_problem(dataset, prior)
    est = Estimate(traj, landmarks, label)
    q = np.asarray(rounding, dtype=float)

    def file_term(lin: Linearized) -> float:  # positions: the tangent is the coordinates
        return file_rounding(lin.A, tangent_D_coordinates(traj, len(landmarks)), q)

    lin, rule = judged(problem, est, Estimate.of(best), file_term, best.converged)
    fo = first_order(lin)

    def with_heading(t: np.ndarray) -> np.ndarray:
        return np.column_stack([t, np.zeros(len(t))])

    diffs = differences(
        with_heading(traj),
        landmarks,
        with_heading(best.trajectory),
        best.landmarks,
        pose_ids=np.arange(dataset.n_poses),
        landmark_ids=np.asarray(dataset.landmark_ids),
        align=align,
        headings=False,
    )
    t2 = time.perf_counter()
    full = digits is None or digits >= FULL_PRECISION_DIGITS
    return VerifyReport(
        problem=dataset.name,
        estimate=label,
        model=dataset.model,
        convention=f"course (prior {prior})",
        optimum=best.label,
        reference_converged=best.converged,
        chi2_estimate=fo.chi2,
        chi2_optimum=rule.optimum.chi2,
        first_order=fo,
        precision=Precision(digits, full, rule.file_rounding),
        rule=rule,
        differences=diffs,
        notes=tuple(notes),
        timings={"optimum": t1 - t0, "analysis": t2 - t1, "total": t2 - t0},
    )
