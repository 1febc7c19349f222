"""Ground-truth trajectories for ``--ground-truth``: a TUM file, a ground-truth graph whose
relative-pose edges compose the trajectory, or a course file's own ``gt_traj``.

Poses are matched by id (a TUM timestamp is a pose id) or, with ``match='order'``, by order.
Course poses are positions: their headings are 0 on both sides, so the rotation errors are 0.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from native.io.estimates import Match, match, read_estimate, sniff_format
from native.pose_graph.initialization import chain_poses
from native.pose_graph.trajectory_metrics import TrajectoryErrors, trajectory_errors
from native.schema.dataset import Dataset, DatasetError
from native.schema.pose_graph import PoseGraph, PoseGraphError

BUILTIN = "dataset"
"""``--ground-truth`` without a file: the course file's own ``gt_traj``."""


def _is_tum(path: Path) -> bool:
    try:
        head = path.read_text(encoding="utf-8", errors="replace")[:4096]
    except OSError as exc:
        raise PoseGraphError(f"cannot read ground truth {path}: {exc.strerror or exc}") from None
    try:
        return sniff_format(path, head) == "tum"
    except PoseGraphError:
        return False


def pose_graph_truth(
    graph: PoseGraph, path: str | Path, fmt: str | None = None, by: Match = "id"
) -> np.ndarray:
    """Ground-truth poses (n_poses, 3) in ``graph``'s order from ``path``: TUM, or a graph
    file in ``fmt`` (default: inferred from the name) chained from its pose 0."""
    from native import io

    path = Path(path)
    if str(path) == BUILTIN:
        raise PoseGraphError(
            "--ground-truth needs a file for a pose graph (a TUM trajectory or a ground-truth "
            "graph); only course datasets carry their own"
        )
    if _is_tum(path):
        return match(graph, read_estimate(path, "tum"), by, poses_only=True).poses
    truth = io.read(path, fmt)
    poses = chain_poses(truth)
    row = {int(i): k for k, i in enumerate(truth.pose_ids.tolist())}
    missing = [int(i) for i in graph.pose_ids.tolist() if int(i) not in row]
    if missing:
        raise PoseGraphError(
            f"{path}: pose id {missing[0]} of the problem is not in the ground truth "
            f"({len(missing)} missing)"
        )
    return poses[[row[int(i)] for i in graph.pose_ids.tolist()]]


def course_truth(dataset: Dataset, path: str | Path) -> np.ndarray:
    """Ground-truth poses (n_poses, 3) of a course dataset: its ``gt_traj`` (``path`` =
    `BUILTIN`) or a TUM file matched by order, headings 0."""
    if str(path) == BUILTIN:
        return np.column_stack([dataset.gt_traj, np.zeros(dataset.n_poses)])
    est = read_estimate(path, "tum")
    if len(est.poses) != dataset.n_poses:
        raise DatasetError(
            f"{path}: the ground truth has {len(est.poses)} poses, {dataset.name} {dataset.n_poses}"
        )
    return np.column_stack([est.poses[:, :2], np.zeros(dataset.n_poses)])


def errors_against(poses: np.ndarray, truth: np.ndarray, delta: int) -> TrajectoryErrors:
    """`TrajectoryErrors` with a one-line error for a delta the trajectory cannot take."""
    if not 1 <= delta < len(poses):
        raise DatasetError(f"--delta {delta}: needs 1 <= delta < {len(poses)} (the poses)")
    return trajectory_errors(poses, truth, delta)
