"""Initial values of a pose graph: the file's vertices, else chained relative poses; landmarks
from their first measurement.

Chaining walks the relative-pose factors in file order, as GTSAM's ``load2D`` does for a file
without vertex lines: pose 0 at the origin, then each factor with one known end places the
other (``p_j = p_i * z``, or ``p_i = p_j * z^{-1}`` for a factor read backwards). Factors
between two unknown poses are revisited until nothing changes; poses still unknown (a
graph that is not connected, which the readers refuse) stay at the origin.
"""

from __future__ import annotations

import numpy as np

from . import se2
from .pose_graph import PoseGraph


def chain_poses(graph: PoseGraph) -> np.ndarray:
    """Poses (n_poses, 3) by composing the relative-pose measurements from pose 0."""
    table = graph.relative_pose
    poses = np.zeros((graph.n_poses, 3))
    if graph.n_poses == 0:
        return poses
    known = np.zeros(graph.n_poses, dtype=bool)
    known[0] = True
    pending = np.arange(table.size)
    while pending.size:
        still: list[int] = []
        for k in pending:
            i, j = int(table.i[k]), int(table.j[k])
            if known[i] and not known[j]:
                poses[j] = se2.compose(poses[i], table.z[k])
                known[j] = True
            elif known[j] and not known[i]:
                poses[i] = se2.compose(poses[j], se2.inverse(table.z[k]))
                known[i] = True
            elif not known[i]:
                still.append(int(k))
        if len(still) == pending.size:
            break
        pending = np.asarray(still, dtype=np.int64)
    return poses


def landmarks_from_measurements(graph: PoseGraph, poses: np.ndarray) -> np.ndarray:
    """Landmarks (n_landmarks, 2) placed from their first measurement (xy before bearing-range)
    seen from ``poses``; a landmark with none stays at the origin."""
    landmarks = np.zeros((graph.n_landmarks, 2))
    seen = np.zeros(graph.n_landmarks, dtype=bool)
    br = graph.bearing_range
    local_br = br.z[:, 1:2] * np.column_stack([np.cos(br.z[:, 0]), np.sin(br.z[:, 0])])
    for table, local in ((graph.landmark_xy, graph.landmark_xy.z), (br, local_br)):
        _, first = np.unique(table.j, return_index=True)
        first = first[~seen[table.j[first]]]
        lm = table.j[first]
        landmarks[lm] = se2.transform_from(poses[table.i[first]], local[first])
        seen[lm] = True
    return landmarks


def initial_values(graph: PoseGraph) -> tuple[np.ndarray, np.ndarray]:
    """``(poses (n_poses, 3), landmarks (n_landmarks, 2))``: the file's, else derived."""
    poses = graph.poses.copy() if graph.poses is not None else chain_poses(graph)
    landmarks = (
        graph.landmarks.copy()
        if graph.landmarks is not None
        else landmarks_from_measurements(graph, poses)
    )
    return poses, landmarks
