"""Initial values of a pose graph: the file's vertices, else chained relative poses; landmarks
from their first measurement.

Chaining walks the relative-pose factors in file order, as GTSAM's ``load2D`` does for a file
without vertex lines: pose 0 at the origin, then each factor with one known end places the
other (``p_j = p_i * z``, or ``p_i = p_j * z^{-1}`` for a factor read backwards). Factors
between two unknown poses are revisited until nothing changes; poses still unknown (a
graph that is not connected, which the readers refuse) stay at the origin.
"""

from __future__ import annotations

import math

import numpy as np

from ..schema.pose_graph import PoseGraph
from . import se2


def _wrap(theta: float) -> float:
    """`native.pose_graph.se2.wrap_angle` of one angle."""
    return theta if -math.pi <= theta < math.pi else (theta + math.pi) % (2.0 * math.pi) - math.pi


def _compose(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, ...]:
    """`native.pose_graph.se2.compose` of one pair, in Python floats (a walk of single steps:
    numpy's per-call overhead would be all of its cost)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], _wrap(a[2] + b[2]))


def _inverse(a: tuple[float, ...]) -> tuple[float, ...]:
    """`native.pose_graph.se2.inverse` of one pose."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-(c * a[0] + s * a[1]), s * a[0] - c * a[1], _wrap(-a[2]))


def chain_poses(graph: PoseGraph) -> np.ndarray:
    """Poses (n_poses, 3) by composing the relative-pose measurements from pose 0."""
    table = graph.relative_pose
    poses = np.zeros((graph.n_poses, 3))
    if graph.n_poses == 0:
        return poses
    placed: list[tuple[float, ...] | None] = [None] * graph.n_poses
    placed[0] = (0.0, 0.0, 0.0)
    first, second = table.i.tolist(), table.j.tolist()
    z = [tuple(row) for row in table.z.tolist()]
    pending = list(range(table.size))
    while pending:
        still: list[int] = []
        for k in pending:
            i, j = first[k], second[k]
            pi, pj = placed[i], placed[j]
            if pi is not None and pj is None:
                placed[j] = _compose(pi, z[k])
            elif pj is not None and pi is None:
                placed[i] = _compose(pj, _inverse(z[k]))
            elif pi is None:
                still.append(k)
        if len(still) == len(pending):
            break
        pending = still
    for n, pose in enumerate(placed):
        if pose is not None:
            poses[n] = pose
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
