"""``slam-xcheck compare`` on pose-graph files, and `compare_pose_graph`'s ability to fail."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from helpers import assert_one_line_error, run_cli
from public_data import data_path

from compare.checks.agreement import Judge
from compare.checks.pose_graph import _divergence_checks, compare_pose_graph
from compare.problem import pose_graph_problem
from compare.tolerances import Tolerances
from native import io
from native.pose_graph.initialization import initial_values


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
    # native's estimate is stationary in g2o's cost, not in GTSAM's, and its chi2 is g2o's
    assert {"optimality", "reported cost", "GTSAM's error"} <= failed


def test_mixed_inputs_in_one_report_and_one_json(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """A .npz dataset and a pose graph in one run: both printed, one JSON, one report with
    the pose graph's figures."""
    g2o = data_path("simulation-pose-landmark.g2o")
    npz = Path(__file__).resolve().parents[1] / "data" / "sim_linear.npz"
    out, report = tmp_path / "c.json", tmp_path / "report"
    code, stdout, err = run_cli(
        capsys, "compare", npz, g2o, "--json", out, "--report", report, "--methods", "cholmod"
    )
    assert code == 0, stdout + err
    assert "1 dataset(s): everything agrees" in stdout
    assert "1 pose graph(s): everything agrees" in stdout
    doc = json.loads(out.read_text())
    assert doc["passed"] is True
    assert [d["name"] for d in doc["datasets"]] == ["sim_linear"]
    assert [g["name"] for g in doc["pose_graphs"]] == ["simulation-pose-landmark"]
    assert set(doc["pose_graphs"][0]["timings"]) >= {"linearization", "marginals", "gtsam"}
    text = (report / "report.md").read_text()
    assert "## sim_linear" in text
    assert "## simulation-pose-landmark" in text
    for figure in ("estimate", "difference", "ellipses", "factors", "cost"):
        assert (report / f"simulation-pose-landmark_{figure}.png").stat().st_size > 0
        assert f"simulation-pose-landmark_{figure}.png" in text
    code, _, err = run_cli(capsys, "compare", g2o, "--report", tmp_path / "c.json")
    assert_one_line_error(code, err, "it is a file, not a folder")


def test_gauss_newton_diverging_on_both_backends_is_compared_step_for_step(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """victoria_park from chained odometry: the first GN step raises chi2 6x on both
    backends. The costs before and after that step are compared, not the estimates (native
    keeps the previous iterate, GTSAM returns the raised one), and the table says why."""
    path = data_path("victoria_park.txt")
    code, stdout, err = run_cli(capsys, "compare", path, "--format", "gtsam")
    assert code == 0, stdout + err
    assert "Gauss-Newton step 1 raises chi2 on both backends" in stdout
    assert "1 pose graph(s): everything agrees (1: Gauss-Newton diverges on both" in stdout
    result = compare_pose_graph(io.read(path, "gtsam"), Tolerances())
    assert result.diverged
    names = {c.name for c in result.checks if c.run != "linearization"}
    assert names == {"cost before", "divergence", "reader", "global"}
    row = next(c for c in result.checks if c.name == "global")
    assert not row.judged, row  # bearing-range: not applicable, shown with its reason
    assert "bearing-range" in row.detail
    assert not any(c.name.endswith("marginals") for c in result.checks)  # diverged: skipped
    # a different cost before the step would fail (GTSAM's 1e-9 higher); the raised cost is
    # shown, not judged (each side's step from a point far from any optimum)
    reference = result.reference
    last = dataclasses.replace(
        reference.trace[-1], cost_before=reference.trace[-1].cost_before * (1 + 1e-9)
    )
    other = dataclasses.replace(reference, trace=(*reference.trace[:-1], last))
    judge = Judge(pose_graph_problem(result.graph, initial_values(result.graph)[0]))
    checks = {c.name: c for c in _divergence_checks(result.runs[0], result.reference, judge)}
    assert checks["cost before"].passed, checks["cost before"]
    assert not checks["divergence"].judged
    checks = {c.name: c for c in _divergence_checks(result.runs[0], other, judge)}
    assert not checks["cost before"].passed, checks["cost before"]


@pytest.mark.parametrize("command", ["solve", "compare"])
def test_a_failed_factorization_is_one_line_and_exit_4(
    command: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Normal equations CHOLMOD finds not positive definite (here simulated) end in the
    documented exit code 4 with one line naming the file and what still solves it."""
    import numpy as np

    from native.pose_graph import normal_equations as pose_graph_normal_equations

    def refuse(*args: object, **kwargs: object) -> None:
        raise np.linalg.LinAlgError(
            "CHOLMOD could not factorize AᵀA (pivot -1: not positive definite)"
        )

    monkeypatch.setattr(pose_graph_normal_equations, "solve_normal_equations", refuse)
    code, _, err = run_cli(capsys, command, data_path("intel-sesync.g2o"))
    lines = [
        line for line in err.strip().splitlines() if not line.startswith("slam-xcheck compare: [")
    ]
    assert code == 4, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert "intel-sesync: CHOLMOD could not factorize" in lines[0]
    assert "--lm" in lines[0]
