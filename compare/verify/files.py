"""``verify`` on files: read the PROBLEM and the ESTIMATE, judge, add ATE/RPE if asked."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from compare.errors import UsageError
from native.io.estimates import match, read_estimate
from native.schema.dataset import Dataset
from native.schema.pose_graph import PoseGraph

from . import ground_truth as gt
from .options import VerifyOptions, load_problem
from .pose_graph import PoseGraphVerifyConfig, verify_pose_graph
from .progress import SILENT, Progress
from .report import VerifyReport


def verify_files(
    problem: str | Path | PoseGraph | Dataset,
    estimate: str | Path,
    options: VerifyOptions | None = None,
    *,
    progress: Progress = SILENT,
) -> VerifyReport:
    """Read both files (or take a problem already read) and judge the estimate; phases over
    a second (pose graphs) are said on ``progress``."""
    options = options or VerifyOptions()
    if isinstance(problem, str | Path):
        with progress.phase(f"reading {problem}"):
            problem = load_problem(problem, options)
    if isinstance(problem, PoseGraph):
        if options.model is not None:
            raise UsageError("--model applies to course datasets; this problem is a pose graph")
        with progress.phase(f"reading {estimate}"):
            read = read_estimate(estimate, options.estimate_format)
        matched = match(problem, read, options.match)
        config = PoseGraphVerifyConfig(
            convention=options.convention,
            align=options.align,
            initial=options.initial,
        )
        report = verify_pose_graph(problem, matched, config, progress=progress)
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
    from native.io.course_state import read_state  # course files only: their models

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
