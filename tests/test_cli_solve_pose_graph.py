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
