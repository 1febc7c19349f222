"""From parsed lines to a validated `PoseGraph`: ids to indices, and every check that needs
the whole file (duplicate and undefined vertices, positive-definite information, landmarks
never observed, connectivity).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import reduce
from pathlib import Path

import numpy as np

from ..schema.pose_graph import FactorTable, Format, Gauge, PoseGraph
from .lines import Source

MAX_COMPONENTS_LISTED = 4
"""Components named in a "not connected" error (the rest are counted)."""

MAX_SANE = float(np.sqrt(np.finfo(float).max))
"""Largest magnitude of a measurement, vertex or information entry (~1.34e154): the cost
squares them, and a square beyond ``finfo(float).max`` is inf (a numpy overflow warning,
then a NaN factorization). No real map or sensor comes near it."""


@dataclass(frozen=True)
class Edges:
    """Measurements of one factor kind with file ids: ``ids (k, 2)``, ``z (k, d)``,
    ``information (k, d, d)``, ``lines (k,)`` and the tag for messages."""

    tag: str
    ids: np.ndarray
    z: np.ndarray
    information: np.ndarray
    lines: np.ndarray

    @staticmethod
    def empty(tag: str, dim: int) -> Edges:
        """No measurements."""
        return Edges(
            tag,
            np.zeros((0, 2), dtype=np.int64),
            np.zeros((0, dim)),
            np.zeros((0, dim, dim)),
            np.zeros(0, dtype=np.int64),
        )


@dataclass(frozen=True)
class Vertices:
    """Vertex lines: ``ids (n,)``, ``values (n, d)``, ``lines (n,)``."""

    tag: str
    ids: np.ndarray
    values: np.ndarray
    lines: np.ndarray


@dataclass(frozen=True)
class Records:
    """Everything a format module parsed, in file ids."""

    poses: Vertices | None
    """Pose vertex lines; None when the format has none or the file has none."""
    landmarks: Vertices | None
    """Landmark vertex lines; None likewise."""
    relative_pose: Edges
    landmark_xy: Edges
    bearing_range: Edges
    shared_id_space: bool = False
    """Whether poses and landmarks share one id space (g2o: a VERTEX_XY id is never a
    VERTEX_SE2 id)."""
    notes: tuple[str, ...] = field(default_factory=tuple)
    """Remarks of the format module."""


def symmetric(upper: np.ndarray, order: tuple[tuple[int, int], ...], dim: int) -> np.ndarray:
    """Symmetric (k, dim, dim) matrices from ``upper (k, n)`` whose column ``c`` is entry
    ``order[c]`` (and its mirror)."""
    source = np.full(dim * dim, upper.shape[1])  # entries no column names: zero
    for c, (r, s) in enumerate(order):
        source[r * dim + s] = source[s * dim + r] = c
    if (source == upper.shape[1]).any():
        upper = np.column_stack([upper, np.zeros(upper.shape[0])])
    # one gather, not dim^2 strided writes; take keeps the (k, dim, dim) layout C-ordered
    return upper.take(source, axis=1).reshape(-1, dim, dim)


def _check_duplicates(source: Source, vertices: list[Vertices]) -> None:
    if not vertices:
        return
    ids = np.concatenate([v.ids for v in vertices])
    lines = np.concatenate([v.lines for v in vertices])
    order = np.argsort(ids, kind="stable")
    same = np.flatnonzero(ids[order][1:] == ids[order][:-1])
    if same.size:
        first, second = order[same[0]], order[same[0] + 1]
        raise source.error(
            int(max(lines[first], lines[second])),
            f"duplicate vertex id {ids[first]} (also on line {min(lines[first], lines[second])})",
        )


def _check_sane(source: Source, tag: str, values: np.ndarray, lines: np.ndarray, what: str) -> None:
    """Raise at the first line holding a value whose square overflows double (`MAX_SANE`)."""
    if not values.size:
        return
    flat = np.abs(values.reshape(values.shape[0], -1))
    bad = np.flatnonzero(~(flat <= MAX_SANE).all(axis=1))
    if bad.size:
        k = int(bad[0])
        value = flat[k][~(flat[k] <= MAX_SANE)][0]
        raise source.error(
            int(lines[k]),
            f"{tag} {what} {value:.3g} is not sane: its square overflows double precision "
            f"(|value| must be <= {MAX_SANE:.3g})",
        )


def _check_values(source: Source, records: Records) -> None:
    """`_check_sane` on every vertex, measurement and information entry."""
    for v in (records.poses, records.landmarks):
        if v is not None:
            _check_sane(source, v.tag, v.values, v.lines, "value")
    for e in (records.relative_pose, records.landmark_xy, records.bearing_range):
        _check_sane(source, e.tag, e.z, e.lines, "measurement")
        _check_sane(source, e.tag, e.information, e.lines, "information entry")


def _check_positive_definite(source: Source, edges: Edges) -> None:
    if not edges.z.shape[0]:
        return
    info = edges.information
    dim = info.shape[1]
    magnitude = np.abs(info)
    # per entry, not numpy's reductions over the small axes (several times slower)
    scale = reduce(np.maximum, [magnitude[:, r, s] for r in range(dim) for s in range(dim)])
    # Gershgorin: every eigenvalue is >= a_ii - sum_j!=i |a_ij| for some i, so where that
    # bound clears the threshold the matrix passes; eigvalsh decides only the others
    bound = reduce(
        np.minimum,
        [info[:, r, r] - sum(magnitude[:, r, s] for s in range(dim) if s != r) for r in range(dim)],
    )
    doubtful = np.flatnonzero(~(bound > 1e-12 * scale))
    if not doubtful.size:
        return
    smallest = np.full(scale.shape, np.inf)
    smallest[doubtful] = np.linalg.eigvalsh(info[doubtful])[:, 0]
    bad = ~(smallest > 1e-12 * scale)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise source.error(
            int(edges.lines[k]),
            f"{edges.tag} information matrix is not positive definite "
            f"(smallest eigenvalue {smallest[k]:.3g})",
        )


def _index(
    source: Source, ids: np.ndarray, known: np.ndarray, edges: Edges, col: int, what: str
) -> np.ndarray:
    """Indices of ``edges.ids[:, col]`` in the sorted ``known``; raises on an unknown id."""
    wanted = edges.ids[:, col]
    if known.size == 0:
        pos = np.zeros(wanted.shape, dtype=np.int64)
        ok = np.zeros(wanted.shape, dtype=bool)
    elif known[-1] - known[0] == known.size - 1:  # consecutive ids (most files): no search
        pos = wanted - known[0]
        ok = (pos >= 0) & (pos < known.size)
    else:
        pos = np.searchsorted(known, wanted)
        ok = (pos < known.size) & (known[np.minimum(pos, known.size - 1)] == wanted)
    if not ok.all():
        k = int(np.flatnonzero(~ok)[0])
        raise source.error(
            int(edges.lines[k]), f"{edges.tag} refers to undefined {what} vertex {wanted[k]}"
        )
    return pos


def connected_components(n_nodes: int, i: np.ndarray, j: np.ndarray) -> tuple[int, np.ndarray]:
    """Components of the undirected graph with edges ``(i[k], j[k])`` on ``n_nodes`` nodes:
    their count and each node's label, numbered by their smallest node (as
    ``scipy.sparse.csgraph.connected_components`` numbers them, without importing scipy's
    sparse linear algebra for it).

    Min-label hooking with pointer jumping: each root takes the smallest root across its
    edges, then every node jumps to its root; O(log n) sweeps over the edges (a chain of
    odometry hooks in one sweep and collapses in ``log2 n`` jumps).

    Reference: Shiloach & Vishkin, "An O(log n) parallel connectivity algorithm" (1982).
    """
    root = np.arange(n_nodes, dtype=np.int64)
    while True:
        ri, rj = root[i], root[j]
        differ = ri != rj
        if not differ.any():
            break
        ri, rj = ri[differ], rj[differ]
        low = np.minimum(ri, rj)
        np.minimum.at(root, ri, low)
        np.minimum.at(root, rj, low)
        while True:  # pointer jumping: every node to its root
            jumped = root[root]
            if np.array_equal(jumped, root):
                break
            root = jumped
    roots, labels = np.unique(root, return_inverse=True)
    return int(roots.size), labels


def _check_connected(
    source: Source, n_poses: int, pose_ids: np.ndarray, tables: list[tuple[FactorTable, bool]]
) -> None:
    edges_i, edges_j = [], []
    for table, to_pose in tables:
        edges_i.append(table.i)
        edges_j.append(table.j if to_pose else n_poses + table.j)
    i, j = np.concatenate(edges_i), np.concatenate(edges_j)
    n_nodes = int(max(n_poses, (j.max() + 1) if j.size else 0))
    n_comp, labels = connected_components(n_nodes, i, j)
    if n_comp <= 1:
        return
    parts = []
    for c in range(min(n_comp, MAX_COMPONENTS_LISTED)):
        members = np.flatnonzero(labels[:n_poses] == c)
        n_lm = int(np.count_nonzero(labels[n_poses:] == c))
        if members.size:
            parts.append(
                f"poses {pose_ids[members[0]]}..{pose_ids[members[-1]]} ({members.size} poses"
                + (f", {n_lm} landmarks)" if n_lm else ")")
            )
        else:
            parts.append(f"{n_lm} landmarks only")
    more = f" and {n_comp - MAX_COMPONENTS_LISTED} more" if n_comp > MAX_COMPONENTS_LISTED else ""
    raise source.file_error(
        f"the graph is not connected: {n_comp} components: {'; '.join(parts)}{more}"
    )


def _check_observed(
    source: Source,
    landmark_ids: np.ndarray,
    landmarks: Vertices | None,
    observations: list[FactorTable],
) -> None:
    """Raise unless every landmark is the target of some observation."""
    observed = np.zeros(landmark_ids.size, dtype=bool)
    for table in observations:
        observed[table.j] = True
    if not observed.all():
        k = int(np.flatnonzero(~observed)[0])
        line = ""
        if landmarks is not None:
            line = f" (line {landmarks.lines[np.argsort(landmarks.ids)][k]})"
        raise source.file_error(f"landmark {landmark_ids[k]}{line} is never observed")


def build(source: Source, records: Records, fmt: Format, gauge: Gauge) -> PoseGraph:
    """Validate ``records`` and index them into a `PoseGraph`."""
    vertices = [v for v in (records.poses, records.landmarks) if v is not None]
    if records.shared_id_space:
        _check_duplicates(source, vertices)
    else:
        for v in vertices:
            _check_duplicates(source, [v])
    _check_values(source, records)
    rp, xy, br = records.relative_pose, records.landmark_xy, records.bearing_range
    for edges in (rp, xy, br):
        _check_positive_definite(source, edges)
    loops = np.flatnonzero(rp.ids[:, 0] == rp.ids[:, 1])
    if loops.size:
        raise source.error(
            int(rp.lines[loops[0]]), f"{rp.tag} from vertex {rp.ids[loops[0], 0]} to itself"
        )
    observations = [e for e in (xy, br) if e.z.shape[0]]
    if records.poses is not None:
        pose_ids = np.sort(records.poses.ids)
    else:
        pose_ids = np.unique(np.concatenate([rp.ids.ravel()] + [e.ids[:, 0] for e in observations]))
    if records.landmarks is not None:
        landmark_ids = np.sort(records.landmarks.ids)
    else:
        landmark_ids = np.unique(
            np.concatenate([np.zeros(0, np.int64)] + [e.ids[:, 1] for e in observations])
        )
    if records.shared_id_space and records.landmarks is None:
        clash = np.intersect1d(pose_ids, landmark_ids)
        if clash.size:
            raise source.file_error(f"id {clash[0]} is used both as a pose and as a landmark")
    tables = []
    for edges, is_pose in ((rp, True), (xy, False), (br, False)):
        i = _index(source, edges.ids, pose_ids, edges, 0, "pose")
        j = _index(
            source,
            edges.ids,
            pose_ids if is_pose else landmark_ids,
            edges,
            1,
            "pose" if is_pose else "landmark",
        )
        tables.append(
            FactorTable(i=i, j=j, z=edges.z, information=edges.information, line=edges.lines)
        )
    _check_observed(source, landmark_ids, records.landmarks, tables[1:])
    if pose_ids.size == 0:
        raise source.file_error("no poses: the file has no vertex or edge lines")
    _check_connected(
        source, pose_ids.size, pose_ids, [(tables[0], True), (tables[1], False), (tables[2], False)]
    )

    def values(v: Vertices | None) -> np.ndarray | None:
        return None if v is None else v.values[np.argsort(v.ids)]

    notes = list(records.notes)
    if records.poses is None:
        notes.append("no pose vertex lines: poses are initialized by chaining the relative poses")
    if records.landmarks is None and landmark_ids.size:
        notes.append("no landmark vertex lines: landmarks are placed from their first measurement")
    return PoseGraph(
        pose_ids=pose_ids,
        landmark_ids=landmark_ids,
        poses=values(records.poses),
        landmarks=values(records.landmarks),
        relative_pose=tables[0],
        landmark_xy=tables[1],
        bearing_range=tables[2],
        gauge=gauge,
        source_format=fmt,
        path=Path(source.path),
        notes=tuple(notes),
    )
