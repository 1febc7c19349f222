"""``slam-xcheck solve`` on pose-graph files: reference chi2 in the JSON, both backends,
one-line errors with exit code 2."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import assert_one_line_error, run_cli
from public_data import data_path, spec


def test_solve_g2o_json_reports_the_reference_chi2(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    name = "simulation-pose-landmark.g2o"
    out = tmp_path / "solve.json"
    code, stdout, err = run_cli(capsys, "solve", data_path(name), "--json", out)
    assert code == 0, err
    doc = json.loads(out.read_text())
    assert doc["schema"] == "slam-xcheck.solve-pose-graph/1"
    assert doc["dataset"]["format"] == "g2o"
    (result,) = doc["results"]
    np.testing.assert_allclose(result["cost"], spec(name)[2], rtol=1e-6)
    assert len(result["poses"]) == doc["dataset"]["n_poses"]
    assert "native:gn/cholmod" in stdout


def test_solve_gtsam_backend_and_explicit_format(capsys: pytest.CaptureFixture[str]) -> None:
    code, stdout, err = run_cli(
        capsys,
        "solve",
        data_path("example.graph"),
        "--format",
        "gtsam",
        "--backend",
        "gtsam",
        "--optimizer",
        "gn",
        "lm",
    )
    assert code == 0, err
    assert "gtsam:gn/colamd/multifrontal_cholesky: chi2 559.0483261" in stdout
    assert "gtsam:lm/colamd/multifrontal_cholesky: chi2 559.0483261" in stdout


def test_solve_g2o_convention_and_chordal_start(capsys: pytest.CaptureFixture[str]) -> None:
    code, stdout, err = run_cli(
        capsys,
        "solve",
        data_path("simulation-pose-pose.g2o"),
        "--convention",
        "g2o",
        "--initial",
        "chordal",
    )
    assert code == 0, err
    assert "native:gn/cholmod+g2o: chi2 8269.4199" in stdout  # g2o's residual: the published 8269


@pytest.mark.parametrize(
    ("text", "suffix", "args", "fragments"),
    [
        ("EDGE2 0 1 1 0 0 1 0 1 1 0 0\n", ".graph", (), ("cannot tell the format", "--format")),
        ("EDGE_SE2 0 1 1 0 0 1 0 0 1 0\n", ".g2o", (), (":1: EDGE_SE2 has 10 values",)),
        ("EQUIV 1 2\n", ".graph", ("--format", "toro"), ("unknown tag(s) EQUIV (line 1)",)),
    ],
)
def test_bad_pose_graph_file_is_one_line_exit_2(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, text, suffix, args, fragments
) -> None:
    path = tmp_path / f"bad{suffix}"
    path.write_text(text)
    code, _, err = run_cli(capsys, "solve", path, *args)
    assert_one_line_error(code, err, *fragments)


def test_solve_plot_draws_poses_with_headings(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    code, stdout, err = run_cli(
        capsys, "solve", data_path("simulation-pose-landmark.g2o"), "--plot", tmp_path
    )
    assert code == 0, err
    png = tmp_path / "simulation-pose-landmark_poses.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"wrote {png}" in stdout


def test_max_iterations_zero_writes_the_start(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """``--max-iterations 0`` asks for the start written out: the file's own vertices, their
    chi2 as both start and result, no iteration, unconverged, exit 0."""
    from native import io
    from native.pose_graph.initialization import initial_values
    from native.pose_graph.linearization import cost, whiten

    path = data_path("simulation-pose-pose.g2o")
    out, doc_path = tmp_path / "start.g2o", tmp_path / "start.json"
    argv = ("solve", path, "--max-iterations", "0", "--output", out, "--json", doc_path)
    code, stdout, err = run_cli(capsys, *argv)
    assert code == 0, err
    assert "0 iterations, NOT converged" in stdout
    graph = io.read(path)
    poses, landmarks = initial_values(graph)
    (result,) = json.loads(doc_path.read_text())["results"]
    expected = cost(whiten(graph, poses), poses, landmarks)
    assert (result["iterations"], result["converged"], result["trace"]) == (0, False, [])
    np.testing.assert_allclose([result["cost"], result["initial_cost"]], expected, rtol=1e-12)
    np.testing.assert_allclose(io.read(out).poses, graph.poses, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("args", "fragment"),
    [(("--max-iterations", "-1"), "must be >= 0"), (("--backend", "gtsam"), "native run")],
)
def test_max_iterations_zero_or_below_refused_in_one_line(
    capsys: pytest.CaptureFixture[str], args: tuple[str, ...], fragment: str
) -> None:
    argv = ("--max-iterations", "0", *args)
    code, _, err = run_cli(capsys, "solve", data_path("simulation-pose-pose.g2o"), *argv)
    assert_one_line_error(code, err, fragment)
