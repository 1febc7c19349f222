"""Verify a course-model estimate (the state ``x`` of a linear or bearing-range dataset).

The optimum is GTSAM's (`slam_gtsam.solve`: one elimination for the linear model,
Gauss-Newton for bearing-range, Levenberg-Marquardt where GN does not converge) with the
same prior weight on pose 0. chi2 is the course cost ``||b(x)||^2``
(`native.course.linearization.cost`), prior included: the prior fixes the frame, so there is
no gauge to remove.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from native.course.linear_system import PriorWeight
from native.course.linearization import cost, linearize
from native.io.estimates import FULL_PRECISION_DIGITS
from native.schema.dataset import Dataset, Result

from .differences import Align, differences
from .optimality import first_order
from .report import Precision, VerifyReport
from .verdict import judge, tolerance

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
    A, b = linearize(dataset, x, prior=prior)
    fo = first_order(A, b, np.asarray(rounding, dtype=float))
    layout = dataset.layout
    x_opt = layout.join(best.trajectory, best.landmarks)
    chi2_opt = cost(dataset, x_opt, prior=prior)
    tol = tolerance(chi2_opt, fo.rounding_chi2)
    traj, landmarks = layout.split(x)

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
        chi2_optimum=chi2_opt,
        first_order=fo,
        precision=Precision(digits, full, fo.rounding_chi2, fo.rounding_gradient),
        tolerance=tol,
        verdict=judge(fo.chi2 - chi2_opt, fo.predicted_decrease, tol),
        differences=diffs,
        notes=tuple(notes),
        timings={"optimum": t1 - t0, "analysis": t2 - t1, "total": t2 - t0},
    )
