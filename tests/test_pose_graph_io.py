"""Readers and writers of g2o / TORO / iSAM / GTSAM files: every bad input is one line naming
file:line, every supported graph round-trips."""

from __future__ import annotations

import dataclasses
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
from pose_graph_helpers import random_pose_graph
from public_data import data_path, spec

from native import io
from native.io.build import symmetric
from native.schema.dataset import DatasetError
from native.schema.pose_graph import FactorTable, PoseGraph, PoseGraphError

G2O = """\
VERTEX_SE2 0 0 0 0
VERTEX_SE2 1 1 0 0.1
VERTEX_SE2 2 2 0.1 0.2
VERTEX_XY 7 1 2
EDGE_SE2 0 1 1 0 0.1 100 0 0 100 0 400
EDGE_SE2 1 2 1 0.1 0.1 100 0 0 100 0 400
EDGE_SE2_XY 1 7 0 2 10 0 10
"""


def read_text(text: str, name: str = "g.g2o", fmt: str | None = None, **kw) -> PoseGraph:
    return io.read(Path("/nonexistent") / name, fmt, text=text, **kw)


def test_small_g2o_file_is_read() -> None:
    g = read_text(G2O)
    assert (g.n_poses, g.n_landmarks, g.relative_pose.size, g.landmark_xy.size) == (3, 1, 2, 1)
    np.testing.assert_array_equal(g.relative_pose.information[0], np.diag([100.0, 100, 400]))
    np.testing.assert_array_equal(g.relative_pose.line, [5, 6])
    np.testing.assert_array_equal(g.landmark_ids, [7])


def _replace(line_no: int, new: str) -> str:
    lines = G2O.splitlines()
    lines[line_no - 1] = new
    return "\n".join(lines) + "\n"


BAD = {
    "token_count": (
        _replace(5, "EDGE_SE2 0 1 1 0 0.1 100 0 0 100 0"),
        ":5: EDGE_SE2 has 10 values",
    ),
    "non_numeric": (_replace(2, "VERTEX_SE2 1 1 zero 0.1"), ":2: VERTEX_SE2 value 'zero' is not"),
    "underscore": (_replace(2, "VERTEX_SE2 1 1 1_0 0.1"), ":2: VERTEX_SE2 value '1_0' is not a"),
    "nan": (_replace(2, "VERTEX_SE2 1 1 nan 0.1"), ":2: VERTEX_SE2 value nan is not finite"),
    "inf": (_replace(6, "EDGE_SE2 1 2 inf 0.1 0.1 100 0 0 100 0 400"), ":6: EDGE_SE2 value inf"),
    "not_pd": (
        _replace(5, "EDGE_SE2 0 1 1 0 0.1 100 0 0 -100 0 400"),
        ":5: EDGE_SE2 information matrix is not positive definite",
    ),
    "undefined_vertex": (
        _replace(6, "EDGE_SE2 1 5 1 0.1 0.1 100 0 0 100 0 400"),
        ":6: EDGE_SE2 refers to undefined pose vertex 5",
    ),
    "duplicate_vertex": (_replace(3, "VERTEX_SE2 1 2 0.1 0.2"), ":3: duplicate vertex id 1"),
    "pose_id_is_landmark": (_replace(4, "VERTEX_XY 2 1 2"), ":4: duplicate vertex id 2"),
    "unobserved_landmark": (G2O + "VERTEX_XY 8 3 3\n", "landmark 8 (line 8) is never observed"),
    "disconnected": (
        G2O + "VERTEX_SE2 3 0 0 0\nVERTEX_SE2 4 0 0 0\nEDGE_SE2 3 4 1 0 0 1 0 0 1 0 1\n",
        "not connected: 2 components: poses 0..2 (3 poses, 1 landmarks); poses 3..4 (2 poses)",
    ),
    "absurd_id": (_replace(3, "VERTEX_SE2 99999999999 2 0.1 0.2"), ":3: VERTEX_SE2 id beyond"),
    "negative_id": (_replace(3, "VERTEX_SE2 -2 2 0.1 0.2"), ":3: VERTEX_SE2 id '-2' is not"),
    "float_id": (_replace(3, "VERTEX_SE2 2.0 2 0.1 0.2"), ":3: VERTEX_SE2 id '2.0' is not"),
    "self_loop": (_replace(6, "EDGE_SE2 1 1 1 0.1 0.1 100 0 0 100 0 400"), ":6: EDGE_SE2 from"),
    "unknown_tag": (G2O + "FIX 0\nEDGE_SE3:QUAT 0 1\n", "unknown tag(s) FIX (line 8), EDGE_SE3"),
    "empty": ("# nothing\n\n", "no poses"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_one_line_naming_the_problem(case: str) -> None:
    text, expected = BAD[case]
    with pytest.raises(PoseGraphError) as info:
        read_text(text)
    message = str(info.value)
    assert "\n" not in message
    assert expected in message, message
    assert isinstance(info.value, DatasetError)


def test_ignore_tags_skips_them_with_a_note() -> None:
    g = read_text(G2O + "FIX 0\n", ignore_tags=["FIX"])
    assert "ignored tags: FIX" in g.notes


@pytest.mark.parametrize("name", ["g.graph", "g.txt", "g"])
def test_format_is_never_guessed(name: str) -> None:
    with pytest.raises(PoseGraphError, match=r"cannot tell the format.*--format g2o"):
        read_text(G2O, name)


def test_gtsam_format_refuses_noise_load2d_cannot_read() -> None:
    text = "EDGE2 0 1 1 0 0 1 0.5 1 1 0 0\n"
    assert read_text(text, fmt="toro").relative_pose.size == 1
    with pytest.raises(PoseGraphError, match=r":1: noise is neither a diagonal in TORO's"):
        read_text(text, fmt="gtsam")


def test_same_numbers_mean_different_noise_per_format() -> None:
    """The ODOMETRY line of victoria_park.txt: covariance for GTSAM, square-root information
    for iSAM; TORO's order makes the same six numbers a singular information."""
    text = "ODOMETRY 0 1 1 0 0 0.0001 0 0 4e-06 0 4e-06\n"
    gtsam_info = read_text(text, fmt="gtsam").relative_pose.information[0]
    isam_info = read_text(text, fmt="isam").relative_pose.information[0]
    np.testing.assert_allclose(np.diag(gtsam_info), [1e4, 2.5e5, 2.5e5], rtol=1e-12)
    np.testing.assert_allclose(np.diag(isam_info), [1e-8, 1.6e-11, 1.6e-11], rtol=1e-12)
    with pytest.raises(PoseGraphError, match="unknown tag"):
        read_text(text, fmt="toro")


def test_gtsam_landmark_lines_become_bearing_range_as_load2d_does() -> None:
    text = "ODOMETRY 0 1 1 0 0 0.0001 0 0 4e-06 0 4e-06\nLANDMARK 1 5 3 4 0.4 0 0.4\n"
    g = read_text(text, fmt="gtsam")
    br = g.bearing_range
    np.testing.assert_allclose(br.z[0], [np.arctan2(4, 3), 5.0], rtol=1e-15)
    np.testing.assert_allclose(np.diag(br.information[0]), [1 / 0.04, 1 / 0.4], rtol=1e-12)
    assert any("LANDMARK" in n for n in g.notes)


def test_missing_vertices_are_noted() -> None:
    g = read_text("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2_XY 1 9 1 1 1 0 1\n")
    assert g.poses is None
    assert g.landmarks is None
    assert any("chaining" in n for n in g.notes)
    assert any("first measurement" in n for n in g.notes)


def _restricted(graph: PoseGraph, fmt: str) -> PoseGraph:
    """``graph`` with only what ``fmt`` can store (and diagonal noise where it needs it)."""

    def diag(t: FactorTable) -> FactorTable:
        diagonal = np.einsum("kii->ki", t.information)[:, :, None] * np.eye(t.dim)
        return dataclasses.replace(t, information=diagonal)

    if fmt == "g2o":  # one id space: landmarks numbered after the poses
        return dataclasses.replace(
            graph,
            bearing_range=FactorTable.empty(2),
            landmark_ids=graph.n_poses + 10 + graph.landmark_ids,
        )
    if fmt == "isam":
        return dataclasses.replace(
            graph, bearing_range=FactorTable.empty(2), poses=None, landmarks=None
        )
    out = dataclasses.replace(
        graph,
        landmark_xy=FactorTable.empty(2),
        bearing_range=diag(graph.bearing_range),
        landmarks=None if fmt == "toro" else graph.landmarks,
    )
    return (
        dataclasses.replace(out, relative_pose=diag(out.relative_pose)) if fmt == "gtsam" else out
    )


def assert_same_graph(a: PoseGraph, b: PoseGraph, rtol: float) -> None:
    np.testing.assert_array_equal(a.pose_ids, b.pose_ids)
    np.testing.assert_array_equal(a.landmark_ids, b.landmark_ids)
    for x, y in ((a.poses, b.poses), (a.landmarks, b.landmarks)):
        assert (x is None) == (y is None)
        if x is not None:
            np.testing.assert_array_equal(x, y)
    for name in ("relative_pose", "landmark_xy", "bearing_range"):
        ta, tb = getattr(a, name), getattr(b, name)
        np.testing.assert_array_equal(ta.i, tb.i)
        np.testing.assert_array_equal(ta.j, tb.j)
        np.testing.assert_array_equal(ta.z, tb.z)
        np.testing.assert_allclose(ta.information, tb.information, rtol=rtol, atol=0)


@pytest.mark.parametrize("fmt", io.FORMATS)
def test_every_format_round_trips(fmt: str, tmp_path: Path) -> None:
    graph = _restricted(random_pose_graph(np.random.default_rng(21))[0], fmt)
    path = io.write(graph, tmp_path / f"graph.{fmt}", fmt)
    back = io.read(path, fmt)
    again = io.read(io.write(back, tmp_path / f"again.{fmt}", fmt), fmt)
    # g2o stores the information itself (exact); iSAM its Cholesky factor, BR lines standard
    # deviations and GTSAM's EDGE2 covariances (a few ULP)
    rtol = 0 if fmt == "g2o" else 1e-14
    assert_same_graph(graph, back, rtol=rtol)
    assert_same_graph(back, again, rtol=rtol)


@pytest.mark.parametrize(
    ("fmt", "message"),
    [
        ("toro", "toro has no landmark-xy"),
        ("isam", "isam has no bearing-range"),
        ("g2o", "g2o has no bearing-range"),
        ("gtsam", "no exact landmark-xy"),
    ],
)
def test_writer_refuses_what_a_format_cannot_store(fmt: str, message: str, tmp_path: Path) -> None:
    graph = random_pose_graph(np.random.default_rng(22))[0]
    with pytest.raises(ValueError, match=message):
        io.write(graph, tmp_path / "x", fmt)
    assert not list(tmp_path.iterdir()), "a refused write leaves nothing behind"


README_COUNTS = {
    # name: (poses, landmarks, relative-pose, landmark-xy, bearing-range), from the READMEs
    "simulation-pose-landmark.g2o": (41, 36, 40, 257, 0),
    "simulation-pose-pose.g2o": (400, 0, 1773, 0, 0),
    "intel-freiburg.g2o": (1728, 0, 4830, 0, 0),
    "intel-sesync.g2o": (1728, 0, 2512, 0, 0),
    "manhattan-sesync.g2o": (3500, 0, 5453, 0, 0),
    "manhattanOlson3500.txt": (3500, 0, 5598, 0, 0),
    "example.graph": (95, 24, 94, 0, 422),
    "victoria_park.txt": (6969, 151, 6968, 0, 3640),
}


@pytest.mark.parametrize("name", sorted(README_COUNTS))
def test_public_files_have_their_documented_sizes(name: str) -> None:
    fmt, ignore, _ = spec(name)
    g = io.read(data_path(name), fmt, ignore_tags=ignore)
    sizes = (g.n_poses, g.n_landmarks, g.relative_pose.size, g.landmark_xy.size)
    assert (*sizes, g.bearing_range.size) == README_COUNTS[name]


@pytest.mark.parametrize("name", ["simulation-pose-landmark.g2o", "intel-sesync.g2o"])
def test_public_g2o_files_round_trip_exactly(name: str, tmp_path: Path) -> None:
    g = io.read(data_path(name))
    assert_same_graph(g, io.read(io.write(g, tmp_path / name)), rtol=0)


def test_w100_equiv_lines_need_ignore_tags() -> None:
    with pytest.raises(PoseGraphError, match=r"unknown tag\(s\) EQUIV \(line \d+\)"):
        io.read(data_path("w100.graph"), "toro")


def test_missing_file_and_unknown_format_are_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(PoseGraphError, match=r"missing\.g2o: cannot read"):
        io.read(tmp_path / "missing.g2o")
    with pytest.raises(PoseGraphError, match="unknown format 'sba'; choose one of g2o"):
        read_text(G2O, fmt="sba")


@pytest.mark.parametrize("first", [0, 3])
def test_vertex_ids_with_gaps_or_an_offset_are_indexed_and_checked(first: int) -> None:
    ids = [first, first + 2, first + 5] if first == 0 else [first, first + 1, first + 2]
    vertices = "".join(f"VERTEX_SE2 {v} {k} 0 0\n" for k, v in enumerate(ids))
    edges = "".join(f"EDGE_SE2 {i} {j} 1 0 0 1 0 0 1 0 1\n" for i, j in pairwise(ids))
    g = read_text(vertices + edges)
    np.testing.assert_array_equal(g.pose_ids, ids)
    np.testing.assert_array_equal(g.relative_pose.i, [0, 1])
    np.testing.assert_array_equal(g.relative_pose.j, [1, 2])
    for missing in [1, 3, 6] if first == 0 else [2, 6]:
        bad = edges + f"EDGE_SE2 {ids[0]} {missing} 1 0 0 1 0 0 1 0 1\n"
        with pytest.raises(
            PoseGraphError, match=f":6: EDGE_SE2 refers to undefined pose vertex {missing}$"
        ):
            read_text(vertices + bad)


@pytest.mark.parametrize(
    ("information", "positive"),
    [("1 0.6 0.6 1 0.6 1", True), ("1 1 0 1 0 1", False), ("1 0.6 0.6 1 0.6 -1", False)],
    ids=["gershgorin_inconclusive", "singular", "indefinite"],
)
def test_information_is_checked_beyond_the_gershgorin_bound(
    information: str, positive: bool
) -> None:
    text = _replace(5, f"EDGE_SE2 0 1 1 0 0.1 {information}")
    if positive:
        assert read_text(text).relative_pose.size == 2
    else:
        with pytest.raises(PoseGraphError, match=":5: EDGE_SE2 information matrix is not positive"):
            read_text(text)


def test_symmetric_mirrors_the_named_entries_and_zeroes_the_others() -> None:
    upper = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    full = symmetric(upper, ((0, 0), (0, 1), (1, 1)), 2)
    np.testing.assert_array_equal(full, [[[1, 2], [2, 3]], [[4, 5], [5, 6]]])
    diagonal = symmetric(upper[:, [0, 2]], ((0, 0), (2, 2)), 3)
    np.testing.assert_array_equal(diagonal, [np.diag([1.0, 0, 3]), np.diag([4.0, 0, 6])])


@pytest.mark.parametrize("fmt", ["g2o", "toro", "gtsam"])
def test_information_matrices_are_c_ordered(fmt: str) -> None:
    """The solvers have always been given C-ordered (k, d, d) blocks (a layout change may
    change the order of their sums)."""
    text = (
        G2O if fmt == "g2o" else "VERTEX2 0 0 0 0\nVERTEX2 1 1 0 0\nEDGE2 0 1 1 0 0 1 0 1 1 0 0\n"
    )
    g = read_text(text, name="g.g2o" if fmt == "g2o" else "g.graph", fmt=fmt)
    assert g.relative_pose.information.flags["C_CONTIGUOUS"]
    assert g.relative_pose.z.strides[1] == 8


@pytest.mark.parametrize("seed", range(4))
def test_connected_components_match_scipy_csgraph(seed: int) -> None:
    """The reader's own components (it does not import csgraph) are csgraph's: same count,
    same labels (numbered by smallest node), on random sparse graphs with chains."""
    import scipy.sparse
    import scipy.sparse.csgraph

    from native.io.build import connected_components

    rng = np.random.default_rng(seed)
    n = 300
    chain = np.flatnonzero(rng.random(n - 1) < 0.97)  # odometry with a few breaks
    loops = rng.integers(0, n, size=(2, 20))
    i = np.concatenate([chain, loops[0]])
    j = np.concatenate([chain + 1, loops[1]])
    adjacency = scipy.sparse.coo_array((np.ones(i.size), (i, j)), shape=(n, n))
    expected = scipy.sparse.csgraph.connected_components(adjacency, directed=False)
    count, labels = connected_components(n, i, j)
    assert count == expected[0]
    np.testing.assert_array_equal(labels, expected[1])
