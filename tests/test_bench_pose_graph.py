"""compare.bench.pose_graph: one end-to-end run per side, in this process, on intel-freiburg."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from public_data import data_path

from compare.bench.pose_graph import _run


@pytest.mark.parametrize(
    ("backend", "variant"), [("native", "cholmod"), ("gtsam", "colamd"), ("gtsam_loader", "colamd")]
)
def test_each_side_reaches_the_reference_chi2(backend: str, variant: str) -> None:
    path = data_path("intel-freiburg.g2o")
    run = _run(("intel-freiburg.g2o", str(path), backend, variant, 30))
    assert run["converged"] is True
    assert abs(float(run["cost"]) - 359.97253) <= 1e-6 * 359.97253  # type: ignore[arg-type]
    assert 0.0 < float(run["read"]) <= float(run["total"])  # type: ignore[arg-type]
    assert int(run["iterations"]) >= 1  # type: ignore[call-overload]


G2O_RTOL = 1e-7
"""g2o's chi2 against native's in g2o's convention, from the same start, gauge and number of
Gauss-Newton iterations: the same fixed point up to the rounding of two sparse Cholesky
factorizations (~1e-11 relatively on these files); `compare.bench.g2o.CHI2_RTOL`."""


def test_g2o_reaches_native_g2o_convention_chi2() -> None:
    """Real g2o (g2opy) on simulation-pose-pose: its chi2 is native's ``--convention g2o``
    chi2, and both are the published 8269 (jgsimard/RustRobotics, g2o's convention)."""
    from compare.bench.g2o import CHI2_RTOL, chi2_agrees, run_g2o

    pytest.importorskip("g2opy")
    path = data_path("simulation-pose-pose.g2o")
    ours = _run(("simulation-pose-pose.g2o", str(path), "native_g2o", "cholmod", 30))
    assert ours["accepted"] == ours["iterations"]  # converged: every step kept
    theirs = run_g2o(path, int(ours["accepted"]))  # type: ignore[call-overload]
    print(f"g2o chi2 {theirs['cost']!r}, native (g2o convention) {ours['cost']!r}")
    assert CHI2_RTOL == G2O_RTOL
    assert chi2_agrees(float(theirs["cost"]), float(ours["cost"]))  # type: ignore[arg-type]
    np.testing.assert_allclose(float(theirs["cost"]), float(ours["cost"]), rtol=G2O_RTOL)  # type: ignore[arg-type]
    assert abs(float(theirs["cost"]) - 8269.42) < 0.01  # type: ignore[arg-type]
    assert theirs["iterations"] == ours["iterations"]
    assert 0.0 < float(theirs["optimize"]) <= float(theirs["total"])  # type: ignore[arg-type]


def test_a_different_problem_does_not_agree() -> None:
    """The check can fail: GTSAM's convention (8271.70) is not g2o's (8269.42)."""
    from compare.bench.g2o import chi2_agrees

    assert not chi2_agrees(8271.6994, 8269.4199)
    assert chi2_agrees(8269.41992640, 8269.41992640 * (1 + 1e-9))


def test_manhattan_gets_vertices_written_once(tmp_path: Path) -> None:
    """A file without vertices is written as g2o with native's start (chained odometry),
    once; g2o's chi2 at that start is native's initial chi2 in g2o's convention."""
    from compare.bench.g2o import g2o_file, has_vertices, run_g2o
    from native import io

    pytest.importorskip("g2opy")
    source = data_path("manhattan-sesync.g2o")
    assert not has_vertices(source)
    graph = io.read(source, "g2o", gauge="fixed")
    written = g2o_file(graph, tmp_path)
    assert has_vertices(written)
    lines = written.read_text().splitlines()
    assert sum(ln.startswith("VERTEX_SE2") for ln in lines) == graph.n_poses
    stamp = written.stat().st_mtime_ns
    assert g2o_file(graph, tmp_path) == written
    assert written.stat().st_mtime_ns == stamp  # not written again
    ours = _run(("manhattan-sesync.g2o", str(source), "native_g2o", "cholmod", 30))
    theirs = run_g2o(written, int(ours["accepted"]))  # type: ignore[call-overload]
    np.testing.assert_allclose(
        float(theirs["initial_cost"]),  # type: ignore[arg-type]
        float(ours["initial_cost"]),  # type: ignore[arg-type]
        rtol=1e-9,
    )
    np.testing.assert_allclose(float(theirs["cost"]), float(ours["cost"]), rtol=G2O_RTOL)  # type: ignore[arg-type]


def test_bench_cli_prints_the_g2o_column(capsys: pytest.CaptureFixture[str]) -> None:
    """``slam-xcheck bench FILE.g2o``: native, GTSAM and g2o rows and the chi2 verdict."""
    from compare.cli import main

    pytest.importorskip("g2opy")
    path = data_path("simulation-pose-pose.g2o")
    assert main(["bench", str(path), "--repeats", "1"]) == 0
    out = capsys.readouterr().out
    for row in ("| native | cholmod |", "| gtsam | metis |", "| native_g2o | cholmod |"):
        assert row in out, out
    assert "| g2o | eigen |" in out, out
    assert "| g2o / native_g2o |" in out, out
    assert "chi2 equal" in out, out


def test_bench_cli_refuses_npz_options_for_pose_graphs(capsys: pytest.CaptureFixture[str]) -> None:
    from compare.cli import main

    path = data_path("simulation-pose-pose.g2o")
    assert main(["bench", str(path), "--json", "out.json"]) == 2
    assert "--json: for .npz datasets" in capsys.readouterr().err


def test_g2o_with_landmarks_fixes_native_pose_0() -> None:
    """simulation-pose-landmark shares one id space: its lowest id is a landmark. g2o fixes
    the first pose, as native's fixed gauge, and reaches native's g2o-convention chi2 (with
    a landmark fixed instead it would settle at 474.10026, 1.5e-6 away)."""
    from compare.bench.g2o import run_g2o

    pytest.importorskip("g2opy")
    path = data_path("simulation-pose-landmark.g2o")
    ours = _run(("simulation-pose-landmark.g2o", str(path), "native_g2o", "cholmod", 30))
    theirs = run_g2o(path, int(ours["accepted"]))  # type: ignore[call-overload]
    np.testing.assert_allclose(float(theirs["cost"]), float(ours["cost"]), rtol=G2O_RTOL)  # type: ignore[arg-type]


def test_whole_process_rows_time_what_a_user_runs(tmp_path: Path) -> None:
    """solve and verify of simulation-pose-pose in fresh interpreters: both rows, the ratio
    is verify's time over solve's, and the table prints them (no speed is asserted)."""
    from compare.bench.whole_process import pose_graph_rows, render

    path = data_path("simulation-pose-pose.g2o")
    solve, verify = pose_graph_rows("simulation-pose-pose.g2o", path, 1, tmp_path)
    print("\n".join(render([solve, verify])))
    assert solve.label == "solve simulation-pose-pose.g2o --method cholmod"
    assert verify.label.startswith("verify simulation-pose-pose.g2o ")
    assert (tmp_path / "simulation-pose-pose_estimate.npz").is_file()
    assert verify.ratio == pytest.approx(verify.seconds / solve.seconds)
    assert render([solve])[2].startswith("| `solve simulation-pose-pose.g2o --method cholmod` |")


def test_whole_process_reports_a_failing_command(tmp_path: Path) -> None:
    from compare.bench.whole_process import wall_seconds

    with pytest.raises(RuntimeError, match="exit 2"):
        wall_seconds(["solve", str(tmp_path / "missing.g2o")])
