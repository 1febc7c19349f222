"""iSAM's 2D text format: no vertex lines; noise as the upper-triangular square root ``R`` of
the information (``Omega = R^T R``), row-first.

================  =================================================  ========================
tag               values after the tag                               meaning
================  =================================================  ========================
``ODOMETRY``,     ``i j dx dy dtheta r11 r12 r13 r22 r23 r33``       relative pose
``EDGE2``
``LANDMARK``      ``i l x y r11 r12 r22``                            landmark in the frame of
                                                                     pose i
================  =================================================  ========================

Poses are initialized by chaining; landmarks from their first measurement. The writer
stores the upper Cholesky factor of each information matrix.
"""

from __future__ import annotations

import numpy as np

from ..schema.pose_graph import PoseGraph
from .build import Edges, Records
from .lines import Source
from .write import fmt_row, upper

TAGS = ("ODOMETRY", "EDGE2", "LANDMARK")
R3 = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
R2 = ((0, 0), (0, 1), (1, 1))


def _information(values: np.ndarray, order: tuple[tuple[int, int], ...], dim: int) -> np.ndarray:
    R = np.zeros((values.shape[0], dim, dim))
    for c, (r, s) in enumerate(order):
        R[:, r, s] = values[:, c]
    return np.swapaxes(R, -1, -2) @ R


def parse(source: Source) -> Records:
    """`Records` of an iSAM file."""
    ids, v, lines = source.tables(("ODOMETRY", "EDGE2"), 2, 9)
    relative = Edges("ODOMETRY/EDGE2", ids, v[:, :3], _information(v[:, 3:], R3, 3), lines)
    ids, v, lines = source.table("LANDMARK", 2, 5)
    xy = Edges("LANDMARK", ids, v[:, :2], _information(v[:, 2:], R2, 2), lines)
    return Records(None, None, relative, xy, Edges.empty("BR", 2))


def write_lines(graph: PoseGraph) -> list[str]:
    """Lines of ``graph`` in iSAM's format (no vertices; no bearing-range tag: an error)."""
    if graph.bearing_range.size:
        raise ValueError("isam has no bearing-range edge; write this graph as toro or gtsam")
    out: list[str] = []
    for tag, table, ids_j, order in (
        ("ODOMETRY", graph.relative_pose, graph.pose_ids, R3),
        ("LANDMARK", graph.landmark_xy, graph.landmark_ids, R2),
    ):
        R = np.swapaxes(np.linalg.cholesky(table.information), -1, -2)
        for k in range(table.size):
            ids = [graph.pose_ids[table.i[k]], ids_j[table.j[k]]]
            out.append(fmt_row(tag, ids, table.z[k], upper(R[k], order)))
    return out
