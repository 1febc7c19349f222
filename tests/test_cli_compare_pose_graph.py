"""``slam-xcheck compare`` on pose-graph files, and `compare_pose_graph`'s ability to fail."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from helpers import assert_one_line_error, run_cli
from public_data import data_path

from compare.checks.pose_graph import compare_pose_graph
from compare.tolerances import Tolerances
from native import io


def test_compare_pose_graphs_agree(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "c.json"
    code, stdout, err = run_cli(
        capsys,
        "compare",
        data_path("simulation-pose-landmark.g2o"),
        data_path("intel-sesync.g2o"),
        "--json",
        out,
    )
    assert code == 0, stdout + err
    assert "2 pose graph(s): everything agrees" in stdout
    assert "GTSAM's loader drops: {'landmark_xy': (257, 0)}" in stdout
    doc = json.loads(out.read_text())
    assert doc["schema"] == "slam-xcheck.compare-pose-graph/1"
    assert doc["passed"] is True
    assert [g["name"] for g in doc["pose_graphs"]] == ["simulation-pose-landmark", "intel-sesync"]


def test_g2o_convention_is_caught() -> None:
    """g2o's residual has another optimum (chi2 8269.42 vs 8271.70): the checks must fail."""
    graph = io.read(data_path("simulation-pose-pose.g2o"))
    result = compare_pose_graph(graph, Tolerances(), convention="g2o")
    failed = {c.name for c in result.checks if not c.passed}
    print(result.table())
    assert not result.passed
    assert {"cost", "shape", "optimality"} <= failed


def test_mixed_inputs_and_report_are_refused(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    g2o = data_path("simulation-pose-landmark.g2o")
    code, _, err = run_cli(capsys, "compare", g2o, tmp_path / "x.npz")
    assert_one_line_error(code, err, "separate runs")
    code, _, err = run_cli(capsys, "compare", g2o, "--report", tmp_path)
    assert_one_line_error(code, err, "--report and --inject apply to .npz datasets only")
