"""Files as GTSAM's ``load2D`` reads them (``.graph`` files, ``victoria_park.txt``).

=======================  ==============================================  ====================
tag                      values after the tag                            meaning
=======================  ==============================================  ====================
``VERTEX2``,             ``id x y theta``                                pose
``VERTEX_SE2``, ``VERTEX``
``VERTEX_XY``            ``id x y``                                      landmark
``EDGE2``, ``EDGE``,     ``i j dx dy dtheta v1 .. v6``                   relative pose;
``EDGE_SE2``,                                                            *covariance*
``ODOMETRY``                                                             (below)
``BR``                   ``i l bearing range sigma_b sigma_r``           bearing-range
``LANDMARK``             ``i l x y v1 v2 v3``                            converted to
                                                                         bearing-range
=======================  ==============================================  ====================

``load2D`` (``NoiseFormatAUTO``) decides per line from the zero pattern of ``v1 .. v6``: a
diagonal in TORO's order (``v2 = v5 = v6 = 0``) or in g2o's order (``v2 = v3 = v5 = 0``) is a
**covariance** in that order; anything else is refused (as GTSAM refuses it). ``LANDMARK``
``(x, y)`` becomes ``bearing = atan2(y, x)``, ``range = |(x, y)|`` with, when
``|v1 - v3| < 1e-4``, ``sigma_b = sqrt(v1 / 10)``, ``sigma_r = sqrt(v1)`` ("the x-y
covariance ... describes the uncertainty at a range of 10 m"), else ``sigma = 1`` for both.
Landmark ids are their own id space (GTSAM's ``L(id)`` symbols).

Reference: GTSAM ``gtsam/slam/dataset.cpp``, ``createNoiseModel`` and
``ParseMeasurement<BearingRange2D>``.
"""

from __future__ import annotations

import numpy as np

from ..schema.pose_graph import PoseGraph
from .build import Edges, Records, Vertices, symmetric
from .lines import Source
from .toro import TORO_ORDER, bearing_range_edges, bearing_range_lines
from .write import fmt_row, require_diagonal, vertex_lines

EDGE_TAGS = ("EDGE2", "EDGE", "EDGE_SE2", "ODOMETRY")
VERTEX_TAGS = ("VERTEX2", "VERTEX_SE2", "VERTEX")
TAGS = (*EDGE_TAGS, *VERTEX_TAGS, "VERTEX_XY", "BR", "LANDMARK")
G2O_ORDER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))

LANDMARK_RANGE = 10.0
"""Range [m] at which GTSAM takes a ``LANDMARK`` line's x-y variance to hold."""
LANDMARK_ISOTROPY = 1e-4
"""``|v1 - v3|`` below which GTSAM treats a ``LANDMARK`` covariance as isotropic."""


def _covariances(source: Source, v: np.ndarray, lines: np.ndarray) -> np.ndarray:
    nz = v != 0.0
    toro = nz[:, 0] & ~nz[:, 1] & nz[:, 2] & nz[:, 3] & ~nz[:, 4] & ~nz[:, 5]
    g2o = nz[:, 0] & ~nz[:, 1] & ~nz[:, 2] & nz[:, 3] & ~nz[:, 4] & nz[:, 5]
    bad = ~(toro | g2o)
    if bad.any():
        raise source.error(
            int(lines[np.flatnonzero(bad)[0]]),
            "noise is neither a diagonal in TORO's nor in g2o's order: GTSAM's load2D cannot "
            "read it (use --format toro or g2o)",
        )
    return np.where(toro[:, None, None], symmetric(v, TORO_ORDER, 3), symmetric(v, G2O_ORDER, 3))


def _landmarks(source: Source) -> Edges:
    ids, v, lines = source.table("LANDMARK", 2, 5)
    bearing = np.arctan2(v[:, 1], v[:, 0])
    rng = np.hypot(v[:, 0], v[:, 1])
    isotropic = np.abs(v[:, 2] - v[:, 4]) < LANDMARK_ISOTROPY
    if (isotropic & ~(v[:, 2] > 0.0)).any():
        k = int(np.flatnonzero(isotropic & ~(v[:, 2] > 0.0))[0])
        raise source.error(int(lines[k]), "LANDMARK variance is not > 0")
    var_b = np.where(isotropic, v[:, 2] / LANDMARK_RANGE, 1.0)
    var_r = np.where(isotropic, v[:, 2], 1.0)
    information = np.zeros((len(v), 2, 2))
    information[:, 0, 0] = 1.0 / var_b
    information[:, 1, 1] = 1.0 / var_r
    return Edges("LANDMARK", ids, np.column_stack([bearing, rng]), information, lines)


def parse(source: Source) -> Records:
    """`Records` of a file in GTSAM's ``load2D`` reading."""
    ids, v, lines = source.tables(EDGE_TAGS, 2, 9)
    relative = Edges("EDGE2", ids, v[:, :3], np.zeros((len(v), 3, 3)), lines)
    if len(v):
        # both orders load2D accepts are diagonal: the inverse is the diagonal's reciprocal
        variances = np.diagonal(_covariances(source, v[:, 3:], lines), axis1=1, axis2=2)
        information = np.zeros((len(v), 3, 3))
        information[:, np.arange(3), np.arange(3)] = 1.0 / variances
        relative = Edges("EDGE2", ids, v[:, :3], information, lines)
    br, lm = bearing_range_edges(source), _landmarks(source)
    order = np.argsort(np.concatenate([br.lines, lm.lines]), kind="stable")
    merged = Edges(
        "BR/LANDMARK",
        np.concatenate([br.ids, lm.ids])[order],
        np.concatenate([br.z, lm.z])[order],
        np.concatenate([br.information, lm.information])[order],
        np.concatenate([br.lines, lm.lines])[order],
    )
    ids_p, vals_p, lines_p = source.tables(VERTEX_TAGS, 1, 3)
    ids_l, vals_l, lines_l = source.table("VERTEX_XY", 1, 2)
    notes: tuple[str, ...] = ()
    if lm.lines.size:
        notes = ("LANDMARK x-y lines converted to bearing-range as GTSAM's load2D does",)
    return Records(
        poses=Vertices("VERTEX2", ids_p[:, 0], vals_p, lines_p) if lines_p.size else None,
        landmarks=Vertices("VERTEX_XY", ids_l[:, 0], vals_l, lines_l) if lines_l.size else None,
        relative_pose=relative,
        landmark_xy=Edges.empty("LANDMARK", 2),
        bearing_range=merged,
        notes=notes,
    )


def write_lines(graph: PoseGraph) -> list[str]:
    """Lines of ``graph`` as ``load2D`` reads them: ``EDGE2`` with the covariance diagonal in
    g2o's order, ``BR`` with standard deviations (diagonal noise only)."""
    if graph.landmark_xy.size:
        raise ValueError("GTSAM's load2D has no exact landmark-xy line; write it as g2o or isam")
    out: list[str] = []
    out += vertex_lines("VERTEX2", graph.pose_ids, graph.poses)
    out += vertex_lines("VERTEX_XY", graph.landmark_ids, graph.landmarks)
    table = graph.relative_pose
    for k in range(table.size):
        var = 1.0 / require_diagonal(table.information[k], "GTSAM's EDGE2")
        cov = [var[0], 0.0, 0.0, var[1], 0.0, var[2]]
        ids = [graph.pose_ids[table.i[k]], graph.pose_ids[table.j[k]]]
        out.append(fmt_row("EDGE2", ids, table.z[k], cov))
    return out + bearing_range_lines(graph)
