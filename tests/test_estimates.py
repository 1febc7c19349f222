"""Estimate files (native.io.estimates, estimate_text, course_state): round trips, the digits
a file holds, and one-line errors naming the first offending id or line."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pose_graph_helpers import random_pose_graph

from native.io.course_state import read_state, state_bytes
from native.io.estimate_text import text_lines
from native.io.estimates import (
    match,
    npz_bytes,
    read_estimate,
    rounding_bound,
    significant_digits,
)
from native.pose_graph import se2
from native.schema.dataset import DatasetError
from native.schema.layout import StateLayout
from native.schema.pose_graph import PoseGraphError


def _graph(landmarks: bool = True):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(5)
    graph, truth, lms = random_pose_graph(
        rng, n_poses=8, n_landmarks=3 if landmarks else 0, bearing_range=False
    )
    # g2o's poses and landmarks share one id space
    return replace(graph, landmark_ids=100 + graph.landmark_ids), truth, lms


def _write(path: Path, graph, poses, landmarks, fmt: str) -> Path:  # type: ignore[no-untyped-def]
    if fmt == "npz":
        path.write_bytes(npz_bytes(graph, poses, landmarks))
    else:
        path.write_text("\n".join(text_lines(graph, poses, landmarks, fmt)) + "\n")  # type: ignore[arg-type]
    return path


@pytest.mark.parametrize(
    ("fmt", "suffix", "landmarks"),
    [
        ("g2o", ".g2o", True),
        ("npz", ".npz", True),
        ("tum", ".tum", False),
        ("poses", ".txt", False),
    ],
)
def test_written_estimates_read_back_to_the_same_doubles(
    tmp_path: Path, fmt: str, suffix: str, landmarks: bool
) -> None:
    graph, truth, lms = _graph(landmarks)
    path = _write(tmp_path / f"e{suffix}", graph, truth, lms, fmt)
    est = read_estimate(path)
    assert est.format == fmt
    assert est.full_precision, est.significant_digits
    m = match(graph, est)
    np.testing.assert_array_equal(m.poses[:, :2], truth[:, :2])
    # TUM stores the heading as a quaternion: back to within a few ulps
    np.testing.assert_allclose(se2.wrap_angle(m.poses[:, 2] - truth[:, 2]), 0.0, atol=4e-16)
    np.testing.assert_array_equal(m.landmarks, lms.reshape(-1, 2))
    assert m.rounding.shape == (graph.layout.n_cols,)


def test_digits_and_rounding_of_a_six_digit_file(tmp_path: Path) -> None:
    assert [significant_digits(t) for t in ("-1.23457e-05", "0.0100", "100", "0", "3.14159")] == [
        6,
        3,
        3,
        0,
        6,
    ]
    np.testing.assert_allclose(
        rounding_bound(np.array([1.23457, -12.3457, 0.0, 1.23457e-5]), 6),
        [5e-6, 5e-5, 0.0, 5e-11],
        rtol=1e-12,
    )
    path = tmp_path / "six.g2o"
    path.write_text("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1.23457 -2.5 0.785398\nFIX 0\n")
    est = read_estimate(path)
    assert est.significant_digits == 6
    assert not est.full_precision
    np.testing.assert_allclose(est.pose_rounding[1], [5e-6, 5e-6, 5e-7], rtol=1e-12)


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        (
            "a.g2o",
            "VERTEX_SE2 0 0 0 0\nVERTEX_SE3:QUAT 1 0 0 0 0 0 0 1\n",
            "a.g2o:2: VERTEX_SE3:QUAT is a 3D vertex",
        ),
        ("a.g2o", "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 0 1 0 0\n", "a.g2o:2: pose id 0 repeats line 1"),
        ("a.g2o", "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 nan 0 0\n", "a.g2o:2: pose 1 is not finite"),
        ("a.g2o", "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 x 0 0\n", "a.g2o:2: 'x' is not a number"),
        ("a.tum", "0 0 0 0 0 0 0 1\n1 1 0 0.5 0 0 0 1\n", "a.tum:2: pose at 1 is not planar"),
        ("a.tum", "0 0 0 0 0 0 0 1\n0 1 0 0 0 0 0 1\n", "a.tum:2: timestamp 0 repeats"),
        ("a.tum", "1 0 0 0 0 0 0 1\n0 1 0 0 0 0 0 1\n", "a.tum:2: timestamp 0 comes before"),
        ("a.tum", "0 0 0 0 0 0 0 1\n1 1 0 0 0 0 0.3 0.3\n", "a.tum:2: quaternion norm"),
        ("a.txt", "# c\n0 0 0 0 0\n", "a.txt:2: cannot tell the estimate format"),
        ("b.txt", "0 0 0 0\n1 1 0 0 5\n", "b.txt:2: 'id x y theta' needs 4 values"),
    ],
)
def test_bad_estimate_files_name_the_line(
    tmp_path: Path, name: str, text: str, message: str
) -> None:
    path = tmp_path / name
    path.write_text(text)
    fmt = "poses" if name == "b.txt" else None
    with pytest.raises(PoseGraphError) as info:
        read_estimate(path, fmt)
    assert message in str(info.value).replace(str(tmp_path) + "/", ""), str(info.value)
    assert "\n" not in str(info.value)


def test_ids_that_do_not_match_the_problem_are_named(tmp_path: Path) -> None:
    graph, truth, lms = _graph()
    lines = text_lines(graph, truth, lms, "g2o")
    vertices = [line for line in lines if line.startswith("VERTEX")]
    missing = tmp_path / "missing.g2o"
    missing.write_text("\n".join(v for v in vertices if not v.startswith("VERTEX_SE2 3 ")) + "\n")
    with pytest.raises(PoseGraphError, match="pose id 3 of the problem is missing"):
        match(graph, read_estimate(missing))
    extra = tmp_path / "extra.g2o"
    extra.write_text("\n".join([*vertices, "VERTEX_SE2 99 0 0 0"]) + "\n")
    with pytest.raises(PoseGraphError, match=rf"extra.g2o:{len(vertices) + 1}: pose id 99 is not"):
        match(graph, read_estimate(extra))
    no_landmarks = tmp_path / "poses.g2o"
    no_landmarks.write_text("\n".join(v for v in vertices if v.startswith("VERTEX_SE2")) + "\n")
    with pytest.raises(PoseGraphError, match="the estimate has no landmarks; the problem has 3"):
        match(graph, read_estimate(no_landmarks))
    pose_only, _, _ = _graph(landmarks=False)
    with_landmark = _landmark_file(tmp_path, vertices)
    with pytest.raises(PoseGraphError, match=r"with_landmarks.g2o:9: landmark id 200 given, but"):
        match(pose_only, read_estimate(with_landmark))


def _landmark_file(tmp_path: Path, vertices: list[str]) -> Path:
    path = tmp_path / "with_landmarks.g2o"
    poses = [v for v in vertices if v.startswith("VERTEX_SE2")]
    path.write_text("\n".join([*poses, "VERTEX_XY 200 1 2"]) + "\n")
    return path


def test_tum_by_order_when_timestamps_are_not_ids(tmp_path: Path) -> None:
    graph, truth, _ = _graph(landmarks=False)
    lines = text_lines(graph, truth, np.zeros((0, 2)), "tum")
    path = tmp_path / "t.tum"
    path.write_text(
        "\n".join(f"{k + 0.5} " + line.split(" ", 1)[1] for k, line in enumerate(lines))
    )
    est = read_estimate(path)
    with pytest.raises(PoseGraphError, match="pass --match order"):
        match(graph, est)
    np.testing.assert_array_equal(match(graph, est, "order").poses[:, :2], truth[:, :2])
    short = tmp_path / "short.tum"
    short.write_text("\n".join(lines[:-1]))
    with pytest.raises(PoseGraphError, match="has 7 poses, the problem 8"):
        match(graph, read_estimate(short), "order")


def test_npz_with_a_course_state_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "x.npz"
    np.savez(path, x=np.zeros(4))
    with pytest.raises(PoseGraphError, match="holds 'x': a course state"):
        read_estimate(path)


LAYOUT = StateLayout(n_poses=3, n_landmarks=2)


@pytest.mark.parametrize("suffix", [".npz", ".npy", ".csv"])
def test_course_states_round_trip(tmp_path: Path, suffix: str) -> None:
    x = np.random.default_rng(3).normal(size=LAYOUT.n_cols)
    path = tmp_path / f"x{suffix}"
    path.write_bytes(state_bytes(path, LAYOUT, x))
    back, rounding, digits = read_state(path, LAYOUT)
    np.testing.assert_array_equal(back, x)
    assert digits is None or digits >= 15
    np.testing.assert_array_less(rounding, 1e-15 * (1 + np.abs(x)))


def test_course_state_from_traj_and_landmarks_and_its_errors(tmp_path: Path) -> None:
    traj, lms = np.arange(6.0).reshape(3, 2), -np.arange(4.0).reshape(2, 2)
    path = tmp_path / "tl.npz"
    np.savez(path, traj=traj, landmarks=lms)
    np.testing.assert_array_equal(read_state(path, LAYOUT)[0], LAYOUT.join(traj, lms))
    np.savez(path, traj=traj[:2], landmarks=lms)
    with pytest.raises(DatasetError, match=r"'traj' has shape \(2, 2\); expected \(3, 2\)"):
        read_state(path, LAYOUT)
    csv = tmp_path / "x.csv"
    csv.write_text("1.5, 2.25\n3\n")
    with pytest.raises(DatasetError, match=r"3 values; the problem needs 10 = 2 x \(3 poses \+ 2"):
        read_state(csv, LAYOUT)
    csv.write_text(",".join(["1.5"] * 9 + ["nan"]))
    with pytest.raises(DatasetError, match=r"x\[9\] \(landmark 1 y\) is nan"):
        read_state(csv, LAYOUT)
    csv.write_text("\n".join(["1.23457"] * 10))
    _, rounding, digits = read_state(csv, LAYOUT)
    assert digits == 6
    np.testing.assert_allclose(rounding, 5e-6, rtol=1e-12)
    poses = tmp_path / "p.npz"
    np.savez(poses, poses=np.zeros((3, 3)))
    with pytest.raises(DatasetError, match="it holds 'poses': a pose-graph estimate"):
        read_state(poses, LAYOUT)
