"""TORO's 2D text format (also GTSAM's ``.graph`` files, read as TORO defines them).

=============  ==================================================  ==========================
tag            values after the tag                                meaning
=============  ==================================================  ==========================
``VERTEX2``    ``id x y theta``                                    pose
``EDGE2``      ``i j dx dy dtheta inf_ff inf_fs inf_ss inf_rr      relative pose, information
               inf_fr inf_sr``                                     (f forward x, s sideways
                                                                   y, r rotation)
``BR``         ``i l bearing range sigma_bearing sigma_range``     bearing-range (GTSAM's
                                                                   extension), standard
                                                                   deviations [rad, m]
=============  ==================================================  ==========================

Landmark ids are their own id space. GTSAM's ``load2D`` reads the same ``EDGE2`` numbers as a
*covariance* (format ``gtsam``); they agree on the identity matrices of ``example.graph`` and
``w100.graph`` and on nothing else. TORO's ``EQUIV`` lines are not supported (pass
``ignore_tags``).
"""

from __future__ import annotations

import numpy as np

from ..schema.pose_graph import PoseGraph
from .build import Edges, Records, Vertices, symmetric
from .lines import Source
from .write import fmt_row, require_diagonal, upper, vertex_lines

TAGS = ("VERTEX2", "EDGE2", "BR")
TORO_ORDER = ((0, 0), (0, 1), (1, 1), (2, 2), (0, 2), (1, 2))
"""Matrix entries of ``inf_ff inf_fs inf_ss inf_rr inf_fr inf_sr``."""


def bearing_range_edges(source: Source) -> Edges:
    """``BR i l bearing range sigma_b sigma_r`` lines as information ``diag(sigma^-2)``."""
    ids, v, lines = source.table("BR", 2, 4)
    bad = ~(v[:, 2:] > 0.0).all(axis=1)
    if bad.any():
        raise source.error(int(lines[np.flatnonzero(bad)[0]]), "BR standard deviation is not > 0")
    information = np.zeros((len(v), 2, 2))
    information[:, 0, 0] = v[:, 2] ** -2.0
    information[:, 1, 1] = v[:, 3] ** -2.0
    return Edges("BR", ids, v[:, :2], information, lines)


def bearing_range_lines(graph: PoseGraph) -> list[str]:
    """``BR`` lines of ``graph`` (diagonal information only)."""
    table = graph.bearing_range
    out = []
    for k in range(table.size):
        sigma = require_diagonal(table.information[k], "BR") ** -0.5
        ids = [graph.pose_ids[table.i[k]], graph.landmark_ids[table.j[k]]]
        out.append(fmt_row("BR", ids, table.z[k], sigma))
    return out


def parse(source: Source) -> Records:
    """`Records` of a TORO file."""
    ids, v, lines = source.table("EDGE2", 2, 9)
    poses = source.table("VERTEX2", 1, 3)
    return Records(
        poses=Vertices("VERTEX2", poses[0][:, 0], poses[1], poses[2]) if poses[2].size else None,
        landmarks=None,
        relative_pose=Edges("EDGE2", ids, v[:, :3], symmetric(v[:, 3:], TORO_ORDER, 3), lines),
        landmark_xy=Edges.empty("LANDMARK", 2),
        bearing_range=bearing_range_edges(source),
    )


def write_lines(graph: PoseGraph) -> list[str]:
    """Lines of ``graph`` in TORO (landmark-xy factors have no TORO tag: an error)."""
    if graph.landmark_xy.size:
        raise ValueError("toro has no landmark-xy edge; write this graph as g2o or isam")
    out: list[str] = []
    out += vertex_lines("VERTEX2", graph.pose_ids, graph.poses)
    table = graph.relative_pose
    for k in range(table.size):
        ids = [graph.pose_ids[table.i[k]], graph.pose_ids[table.j[k]]]
        out.append(fmt_row("EDGE2", ids, table.z[k], upper(table.information[k], TORO_ORDER)))
    return out + bearing_range_lines(graph)
