"""Validate any solver's output: an estimate judged against GTSAM's optimum of the problem.

`verify_files` reads a PROBLEM (anything ``solve`` reads) and an ESTIMATE (a pose-graph
estimate, `native.io.estimates`; or a course state, `native.io.course_state`) and returns a
`VerifyReport` whose verdict is optimal, stationary elsewhere or not converged
(`compare.verify.verdict`). `assert_optimal` is the same for a user's own tests.

Modules: `optimality` (gradient, predicted decrease, rounding), `verdict`, `differences`
(gauge and per-variable differences), `pose_graph` and `course` (the two problem kinds),
`ground_truth` (ATE/RPE), `report`, `output` (``solve --output``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from native.schema.dataset import Dataset
from native.schema.pose_graph import PoseGraph, PoseGraphEstimate

from .differences import ALIGNS as ALIGNS
from .options import VerifyOptions as VerifyOptions
from .options import load_problem as load_problem
from .report import VerifyReport as VerifyReport
from .verdict import VERDICTS as VERDICTS
from .verdict import Verdict as Verdict


def verify_files(
    problem: str | Path | PoseGraph | Dataset,
    estimate: str | Path,
    options: VerifyOptions | None = None,
) -> VerifyReport:
    """Read both files (or take a problem already read) and judge the estimate."""
    from dataclasses import replace

    from . import ground_truth as gt

    options = options or VerifyOptions()
    if isinstance(problem, str | Path):
        problem = load_problem(problem, options)
    if isinstance(problem, PoseGraph):
        from native.io.estimates import match, read_estimate

        from .pose_graph import PoseGraphVerifyConfig, verify_pose_graph

        if options.model is not None:
            from compare.errors import UsageError

            raise UsageError("--model applies to course datasets; this problem is a pose graph")
        matched = match(problem, read_estimate(estimate, options.estimate_format), options.match)
        config = PoseGraphVerifyConfig(
            convention=options.convention,
            align=options.align,
            initial=options.initial,
        )
        report = verify_pose_graph(problem, matched, config)
        if options.ground_truth is not None:
            truth = gt.pose_graph_truth(
                problem, options.ground_truth, options.format, options.match
            )
            report = replace(
                report, trajectory=gt.errors_against(matched.poses, truth, options.delta)
            )
        return report
    return _verify_course_file(problem, Path(estimate), options)


def _verify_course_file(dataset: Dataset, estimate: Path, options: VerifyOptions) -> VerifyReport:
    from dataclasses import replace

    from compare.errors import UsageError
    from native.io.course_state import read_state

    from . import ground_truth as gt
    from .course import verify_course

    if options.convention != "gtsam":
        raise UsageError("--convention applies to pose graphs; the course model has no headings")
    x, rounding, digits = read_state(estimate, dataset.layout)
    report = verify_course(
        dataset,
        x,
        rounding,
        prior=options.prior,
        align=options.align,
        digits=digits,
        label=str(estimate),
    )
    if options.ground_truth is not None:
        traj, _ = dataset.layout.split(x)
        poses = np.column_stack([traj, np.zeros(len(traj))])
        truth = gt.course_truth(dataset, options.ground_truth)
        report = replace(report, trajectory=gt.errors_against(poses, truth, options.delta))
    return report


def assert_optimal(
    problem: str | Path | PoseGraph | Dataset,
    estimate: Any,
    **options: Any,
) -> VerifyReport:
    """Assert that ``estimate`` is optimal for ``problem``; returns the report.

    Parameters
    ----------
    problem : path, PoseGraph or Dataset
        The problem (a path is read as ``slam-xcheck verify`` reads it).
    estimate : path, PoseGraphEstimate, (poses, landmarks), poses array, or state x
        For a pose graph: an estimate file, a `PoseGraphEstimate`, poses (n_poses, 3) or
        ``(poses, landmarks (n_landmarks, 2))``, in the problem's order. For a course
        dataset: an estimate file or ``x`` (n_cols,).
    **options
        Fields of `VerifyOptions` (``convention='g2o'``, ``align='se2'``, ...).

    Raises
    ------
    TypeError
        ``problem`` or ``estimate`` is of a kind this does not take (named in the message),
        or an unknown option.
    AssertionError
        The verdict is not optimal; the message is the whole report.
    """
    from .arguments import estimate_report

    try:
        opts = VerifyOptions(**options)
    except TypeError as exc:
        raise TypeError(f"assert_optimal: {exc}") from None
    report = estimate_report(problem, estimate, opts)
    if not report.optimal:
        raise AssertionError(report.pretty_str())
    return report


__all__ = [
    "ALIGNS",
    "VERDICTS",
    "PoseGraphEstimate",
    "Verdict",
    "VerifyOptions",
    "VerifyReport",
    "assert_optimal",
    "load_problem",
    "verify_files",
]
