"""`compare.checks.pose_graph_linearization`: factor blocks gathered from triplets, the
column and residual a difference is named by, and when a difference is named as GTSAM's
approximate ``LogmapDerivative``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse
from pose_graph_helpers import random_pose_graph

from compare.checks.pose_graph_linearization import (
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
    point = (poses, landmarks)
    A, b = linearize(whiten(graph, poses, derivative="gtsam"), poses, landmarks)
    ours = native_side(A, b, graph, table_information(graph), point=point, gtsam_formula=True)
    theirs = gtsam_side(linearize_pose_graph(graph, poses, landmarks), graph, point=point)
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
    # ours takes GTSAM's formula: as its own formula side, what differs is named
    check = compare_pose_graph_linearization(ours, theirs, Tolerances(), gtsam_formula=ours)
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
    moved = dataclasses.replace(ours, cols=cols)
    check = compare_pose_graph_linearization(moved, theirs, Tolerances(), gtsam_formula=moved)
    (kind,) = [k for k in check.kinds if not k.passed]
    assert kind.kind == "landmark_xy"
    assert kind.blocks == ("structure",)


def test_other_information_is_named_omega(sides) -> None:  # type: ignore[no-untyped-def]
    _, ours, theirs, _ = sides
    info = dict(ours.information)
    info["bearing_range"] = info["bearing_range"] * 2.0
    heavy = dataclasses.replace(ours, information=info)
    check = compare_pose_graph_linearization(heavy, theirs, Tolerances(), gtsam_formula=heavy)
    (kind,) = [k for k in check.kinds if not k.passed]
    assert kind.kind == "bearing_range"
    assert "Ω (the noise weights)" in kind.blocks


def test_named_only_where_gtsams_formula_explains_it(sides) -> None:  # type: ignore[no-untyped-def]
    _, ours, theirs, _ = sides
    seg = next(s for s in ours.segments if s.kind == "relative_pose")
    f = 2
    off = _scaled_column(ours, seg.row0 + 3 * f, 3, int(seg.first[f]) + 2, 1 + 1e-4)
    # the exact variant differs, GTSAM's formula reproduces GTSAM: named
    explained = compare_pose_graph_linearization(off, theirs, gtsam_formula=ours)
    kind = next(k for k in explained.kinds if k.kind == "relative_pose")
    print(explained.pretty_str())
    assert kind.passed
    baseline = compare_pose_graph_linearization(ours, theirs, gtsam_formula=ours)
    assert kind.n_named >= 1
    assert kind.n_named - baseline.n_named in (0, 1)
    assert explained.criteria[1].result == "named"
    assert f"{kind.n_named} named" in explained.criteria[1].detail
    # GTSAM's formula as far off as the exact one (a fault is in both): fails
    both = compare_pose_graph_linearization(off, theirs, gtsam_formula=off)
    assert not next(k for k in both.kinds if k.kind == "relative_pose").passed
    assert both.criteria[1].result == "FAIL"
    # no formula side: nothing is named
    alone = compare_pose_graph_linearization(off, theirs)
    assert not next(k for k in alone.kinds if k.kind == "relative_pose").passed


@pytest.mark.parametrize("name", ["intel-sesync.g2o", "w100.graph", "simulation-pose-landmark.g2o"])
def test_public_graphs_agree_with_named_factors_and_faults_fail(name: str) -> None:
    """native vs GTSAM at the start passes (GTSAM's approximate factors named); one
    Jacobian sign flipped, or every information scaled by 1 + 1e-6, fails."""
    from public_data import data_path, spec

    from compare.checks.pose_graph_depth import linearization_check, native_pose_graph_side
    from native import io
    from native.pose_graph.initialization import initial_values

    fmt, ignore, _ = spec(name)
    graph = io.read(data_path(name), fmt, ignore_tags=ignore)
    start = initial_values(graph)
    side = native_pose_graph_side(graph, start)
    check = linearization_check(graph, side, start, Tolerances())
    print(check.pretty_str())
    assert check.passed, check.pretty_str()
    assert check.n_named > 0

    def flipped(poses, landmarks, derivative):  # type: ignore[no-untyped-def]
        A, b = side.linearize(poses, landmarks, derivative)
        A = A.tocsr(copy=True)
        row = 3 * (graph.gauge == "prior") + 3 * 5  # relative-pose factor 5, row e_x
        lo = A.indptr[row]
        A.data[lo] = -A.data[lo]
        return A, b

    bad = linearization_check(
        graph, dataclasses.replace(side, linearize=flipped), start, Tolerances()
    )
    assert bad.differing == ("relative_pose",), bad.pretty_str()
    kind = next(k for k in bad.kinds if k.kind == "relative_pose")
    assert kind.n_mismatched == 1
    assert kind.worst == 5

    # one factor's information scaled by 1 + 1e-6 (its rows by the square root): the one
    # with the largest rotation error, where GTSAM's formula resolves 1e-6 (at |a| ~ 1e-5
    # its cancellation does not: such a factor is named, tests/test_linearization_rule.py)
    rp = graph.relative_pose
    f = int(
        np.argmax(
            np.abs(relative_pose(start[0][rp.i], start[0][rp.j], rp.z, jacobians=False)[0][:, 2])
        )
    )
    row = 3 * (graph.gauge == "prior") + 3 * f

    def one_heavier(poses, landmarks, derivative):  # type: ignore[no-untyped-def]
        A, b = side.linearize(poses, landmarks, derivative)
        s = np.ones(A.shape[0])
        s[row : row + 3] = np.sqrt(1 + 1e-6)
        return scipy.sparse.diags_array(s) @ A, s * b

    one = linearization_check(
        graph, dataclasses.replace(side, linearize=one_heavier), start, Tolerances()
    )
    kind = next(k for k in one.kinds if k.kind == "relative_pose")
    assert (kind.n_mismatched, kind.worst) == (1, f), one.pretty_str()

    scaled = {k: v * (1 + 1e-6) for k, v in side.information.items()}

    def heavier(poses, landmarks, derivative):  # type: ignore[no-untyped-def]
        A, b = side.linearize(poses, landmarks, derivative)
        return A * np.sqrt(1 + 1e-6), b * np.sqrt(1 + 1e-6)

    weighted = dataclasses.replace(side, linearize=heavier)
    assert not linearization_check(graph, weighted, start, Tolerances()).passed
    same_weights = dataclasses.replace(weighted, information=scaled)
    off = linearization_check(graph, same_weights, start, Tolerances())
    print(off.pretty_str())
    assert not off.passed
