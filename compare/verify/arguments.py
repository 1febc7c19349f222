"""`compare.verify.assert_optimal`'s arguments: what it takes, and a `TypeError` for the rest."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from native.schema.dataset import Dataset, Result
from native.schema.pose_graph import PoseGraph, PoseGraphEstimate

from .options import VerifyOptions, load_problem

if TYPE_CHECKING:
    from .report import VerifyReport

PROBLEM_KINDS = "a path, a native.schema.PoseGraph or a native.schema.dataset.Dataset"
ESTIMATE_KINDS = (
    "a path, a PoseGraphEstimate, poses (n_poses, 3), (poses, landmarks), a Result or a state x"
)


def _array(value: Any, what: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(
            f"assert_optimal: {what} must be numbers, got {type(value).__name__}"
        ) from None
    return a


def estimate_report(problem: Any, estimate: Any, options: VerifyOptions) -> VerifyReport:
    """The `VerifyReport` of any accepted ``(problem, estimate)`` (`assert_optimal`)."""
    from . import verify_files

    if isinstance(problem, VerifyOptions):
        raise TypeError("assert_optimal: options go as keywords (convention='g2o'), not as problem")
    if isinstance(problem, str | Path):
        problem = load_problem(problem, options)
    elif not isinstance(problem, PoseGraph | Dataset):
        hint = (
            " (it looks like an estimate: the problem comes first)"
            if isinstance(problem, PoseGraphEstimate | Result | np.ndarray | tuple)
            else ""
        )
        raise TypeError(
            f"assert_optimal: problem must be {PROBLEM_KINDS}, got {type(problem).__name__}{hint}"
        )
    if isinstance(estimate, str | Path):
        return verify_files(problem, estimate, options)
    if isinstance(estimate, PoseGraph | Dataset):
        raise TypeError(
            f"assert_optimal: estimate must be {ESTIMATE_KINDS}, got a {type(estimate).__name__} "
            "(a problem: pass the problem first, then its estimate)"
        )
    if isinstance(problem, PoseGraph):
        return _pose_graph(problem, estimate, options)
    return _course(problem, estimate, options)


def _pose_graph(graph: PoseGraph, estimate: Any, options: VerifyOptions) -> VerifyReport:
    from .pose_graph import PoseGraphVerifyConfig, arrays_estimate, verify_pose_graph

    if isinstance(estimate, PoseGraphEstimate):
        poses, landmarks = estimate.poses, estimate.landmarks
    elif isinstance(estimate, Result):
        raise TypeError("assert_optimal: a course Result does not fit a pose graph problem")
    elif isinstance(estimate, tuple) and len(estimate) == 2:
        poses, landmarks = _array(estimate[0], "poses"), _array(estimate[1], "landmarks")
    else:
        poses, landmarks = _array(estimate, "estimate"), np.zeros((0, 2))
    if poses.shape != (graph.n_poses, 3):
        raise TypeError(
            f"assert_optimal: poses must have shape ({graph.n_poses}, 3) for {graph.name}, "
            f"got {poses.shape}"
        )
    if landmarks.size != 2 * graph.n_landmarks:
        raise TypeError(
            f"assert_optimal: landmarks must have shape ({graph.n_landmarks}, 2) for "
            f"{graph.name}, got {landmarks.shape}"
        )
    config = PoseGraphVerifyConfig(
        convention=options.convention,
        align=options.align,
        initial=options.initial,
    )
    matched = arrays_estimate(graph, poses, landmarks.reshape(-1, 2))
    return verify_pose_graph(graph, matched, config, label="<arrays>")


def _course(dataset: Dataset, estimate: Any, options: VerifyOptions) -> VerifyReport:
    from .course import verify_course

    if isinstance(estimate, PoseGraphEstimate):
        raise TypeError("assert_optimal: a PoseGraphEstimate does not fit a course dataset")
    if isinstance(estimate, Result):
        x = dataset.layout.join(estimate.trajectory, estimate.landmarks)
    elif isinstance(estimate, tuple) and len(estimate) == 2:
        x = dataset.layout.join(_array(estimate[0], "traj"), _array(estimate[1], "landmarks"))
    else:
        x = _array(estimate, "x").reshape(-1)
    if x.shape != (dataset.n_cols,):
        raise TypeError(
            f"assert_optimal: x must have {dataset.n_cols} entries for {dataset.name}, got {x.size}"
        )
    return verify_course(
        dataset,
        x,
        np.spacing(np.abs(x)),
        prior=options.prior,
        align=options.align,
    )
