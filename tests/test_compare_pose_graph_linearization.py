"""`compare.checks.pose_graph_linearization`: factor blocks gathered from triplets, the
column and residual a difference is named by, and when a difference is GTSAM-limited."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pose_graph_helpers import random_pose_graph

from compare.checks.pose_graph_linearization import (
    GTSAM_LIMITED_LINEARIZATION,
    LinearizedSide,
    compare_pose_graph_linearization,
    gtsam_side,
    native_side,
    table_information,
)
from compare.tolerances import Tolerances
from native.pose_graph.factors import relative_pose
from native.pose_graph.linearization import linearize, whiten
from slam_gtsam.pose_graph import linearize_pose_graph


@pytest.fixture(scope="module")
def sides():  # type: ignore[no-untyped-def]
    graph, _, _ = random_pose_graph(np.random.default_rng(21))
    poses, landmarks = graph.poses, graph.landmarks
    assert poses is not None
    assert landmarks is not None
    A, b = linearize(whiten(graph, poses, derivative="gtsam"), poses, landmarks)
    ours = native_side(A, b, graph, table_information(graph))
    theirs = gtsam_side(linearize_pose_graph(graph, poses, landmarks), graph)
    rp = graph.relative_pose
    residual = relative_pose(poses[rp.i], poses[rp.j], rp.z, jacobians=False)[0]
    return graph, ours, theirs, residual


def _scaled_column(
    side: LinearizedSide, row0: int, rows: int, col: int, f: float
) -> LinearizedSide:
    """A copy with the entries of rows ``row0 .. row0+rows`` in layout column ``col`` scaled."""
    vals = side.vals.copy()
    hit = (side.rows >= row0) & (side.rows < row0 + rows) & (side.cols == col)
    assert hit.any()
    vals[hit] *= f
    return dataclasses.replace(side, vals=vals)


def test_native_and_gtsam_blocks_match_on_a_random_graph(sides) -> None:  # type: ignore[no-untyped-def]
    _, ours, theirs, _ = sides
    check = compare_pose_graph_linearization(ours, theirs, Tolerances())
    print(check.pretty_str())
    assert check.passed, check.pretty_str()
    assert [k.kind for k in check.kinds] == [
        "prior",
        "relative_pose",
        "landmark_xy",
        "bearing_range",
    ]


def test_a_wrong_theta_column_is_named(sides) -> None:  # type: ignore[no-untyped-def]
    graph, ours, theirs, _ = sides
    seg = next(s for s in ours.segments if s.kind == "relative_pose")
    f = 4
    col = int(seg.first[f]) + 2  # θ_i of relative-pose factor 4
    bad = _scaled_column(ours, seg.row0 + 3 * f, 3, col, 1.5)
    check = compare_pose_graph_linearization(bad, theirs, Tolerances())
    (kind,) = [k for k in check.kinds if not k.passed]
    assert kind.kind == "relative_pose"
    assert kind.worst == f
    assert kind.worst_ids == (int(graph.relative_pose.i[f]), int(graph.relative_pose.j[f]))
    assert "∂e/∂θ_i" in kind.blocks
    assert check.differing == ("relative_pose",)


def test_entries_in_other_columns_are_structure(sides) -> None:  # type: ignore[no-untyped-def]
    _, ours, theirs, _ = sides
    seg = next(s for s in ours.segments if s.kind == "landmark_xy")
    cols = ours.cols.copy()
    hit = np.flatnonzero((ours.rows == seg.row0) & (ours.cols == seg.first[0]))
    cols[hit] = seg.first[0] + 3 if seg.first[0] + 3 != seg.second[0] else seg.first[0] + 6
    check = compare_pose_graph_linearization(
        dataclasses.replace(ours, cols=cols), theirs, Tolerances()
    )
    (kind,) = [k for k in check.kinds if not k.passed]
    assert kind.kind == "landmark_xy"
    assert kind.blocks == ("structure",)


def test_other_information_is_named_omega(sides) -> None:  # type: ignore[no-untyped-def]
    _, ours, theirs, _ = sides
    info = dict(ours.information)
    info["bearing_range"] = info["bearing_range"] * 2.0
    check = compare_pose_graph_linearization(
        dataclasses.replace(ours, information=info), theirs, Tolerances()
    )
    (kind,) = [k for k in check.kinds if not k.passed]
    assert kind.kind == "bearing_range"
    assert "Ω (the noise weights)" in kind.blocks


def test_gtsam_limited_only_where_gtsams_formula_explains_it(sides) -> None:  # type: ignore[no-untyped-def]
    _, ours, theirs, residual = sides
    seg = next(s for s in ours.segments if s.kind == "relative_pose")
    f = 2
    small = residual.copy()
    small[:, 2] = 1e-3  # in GTSAM's approximate range
    off = _scaled_column(ours, seg.row0 + 3 * f, 3, int(seg.first[f]) + 2, 1 + 1e-4)
    tol = Tolerances()
    # the exact variant differs, GTSAM's formula reproduces GTSAM: GTSAM-limited
    explained = compare_pose_graph_linearization(
        off, theirs, tol, gtsam_formula=ours, residual=small
    )
    kind = next(k for k in explained.kinds if k.kind == "relative_pose")
    assert kind.passed
    assert kind.n_gtsam_limited == 1
    # GTSAM's formula as far off as the exact one (a fault is in both), and beyond the
    # cancellation's bound at |a| = 1e-3 (~eps |v| / a³ ~ 1e-6): not limited
    both = compare_pose_graph_linearization(off, theirs, tol, gtsam_formula=off, residual=small)
    assert not next(k for k in both.kinds if k.kind == "relative_pose").passed
    # a rotation error outside GTSAM's approximate range: not limited
    large = residual.copy()
    large[:, 2] = 0.1
    outside = compare_pose_graph_linearization(off, theirs, tol, gtsam_formula=ours, residual=large)
    assert not next(k for k in outside.kinds if k.kind == "relative_pose").passed
    # beyond the ceiling: not limited either
    far = _scaled_column(
        ours, seg.row0 + 3 * f, 3, int(seg.first[f]) + 2, 1 + 50 * GTSAM_LIMITED_LINEARIZATION
    )
    capped = compare_pose_graph_linearization(far, theirs, tol, gtsam_formula=ours, residual=small)
    assert not next(k for k in capped.kinds if k.kind == "relative_pose").passed
