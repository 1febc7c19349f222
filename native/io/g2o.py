"""g2o's 2D text format.

=================  ==============================================  =====================
tag                values after the tag                            meaning
=================  ==============================================  =====================
``VERTEX_SE2``     ``id x y theta``                                pose
``VERTEX_XY``      ``id x y``                                      landmark
``EDGE_SE2``       ``i j dx dy dtheta I11 I12 I13 I22 I23 I33``    relative pose, upper
                                                                   triangle of the
                                                                   information, row-first
``EDGE_SE2_XY``    ``i j x y I11 I12 I22``                         landmark in the frame
                                                                   of pose i
=================  ==============================================  =====================

Poses and landmarks share one id space. A file without ``VERTEX_SE2`` lines (SE-Sync's) is
initialized by chaining its edges.
"""

from __future__ import annotations

from ..schema.pose_graph import PoseGraph
from .build import Edges, Records, Vertices, symmetric
from .lines import Source
from .write import fmt_row, upper, vertex_lines

TAGS = ("VERTEX_SE2", "VERTEX_XY", "EDGE_SE2", "EDGE_SE2_XY")
UPPER3 = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
"""Information entries of an ``EDGE_SE2`` line, in file order."""
UPPER2 = ((0, 0), (0, 1), (1, 1))
"""Information entries of an ``EDGE_SE2_XY`` line."""


def _vertices(source: Source, tag: str, dim: int) -> Vertices | None:
    ids, values, lines = source.table(tag, 1, dim)
    return Vertices(tag, ids[:, 0], values, lines) if lines.size else None


def parse(source: Source) -> Records:
    """`Records` of a g2o file."""
    ids, v, lines = source.table("EDGE_SE2", 2, 9)
    relative = Edges("EDGE_SE2", ids, v[:, :3], symmetric(v[:, 3:], UPPER3, 3), lines)
    ids, v, lines = source.table("EDGE_SE2_XY", 2, 5)
    xy = Edges("EDGE_SE2_XY", ids, v[:, :2], symmetric(v[:, 2:], UPPER2, 2), lines)
    return Records(
        poses=_vertices(source, "VERTEX_SE2", 3),
        landmarks=_vertices(source, "VERTEX_XY", 2),
        relative_pose=relative,
        landmark_xy=xy,
        bearing_range=Edges.empty("BR", 2),
        shared_id_space=True,
    )


def write_lines(graph: PoseGraph) -> list[str]:
    """Lines of ``graph`` in g2o (bearing-range factors have no g2o tag: an error)."""
    if graph.bearing_range.size:
        raise ValueError("g2o has no bearing-range edge; write this graph as toro or gtsam")
    shared = set(graph.pose_ids.tolist()) & set(graph.landmark_ids.tolist())
    if shared:
        raise ValueError(f"g2o ids are shared by poses and landmarks; both use {min(shared)}")
    out: list[str] = []
    out += vertex_lines("VERTEX_SE2", graph.pose_ids, graph.poses)
    out += vertex_lines("VERTEX_XY", graph.landmark_ids, graph.landmarks)
    for tag, table, ids_j, order in (
        ("EDGE_SE2", graph.relative_pose, graph.pose_ids, UPPER3),
        ("EDGE_SE2_XY", graph.landmark_xy, graph.landmark_ids, UPPER2),
    ):
        for k in range(table.size):
            ids = [graph.pose_ids[table.i[k]], ids_j[table.j[k]]]
            out.append(fmt_row(tag, ids, table.z[k], upper(table.information[k], order)))
    return out
