"""``slam-xcheck verify`` and ``solve --output/--ground-truth`` from the command line: every
estimate format out and back in is optimal, on the course files, public files and the gtsam
wheel's examples; exit codes; one-line errors; nothing written on failure; ATE/RPE equal to
evo's for the same TUM files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import course_path
from helpers import assert_one_line_error, run_cli
from public_data import data_path, spec
from verify_clients import client

from native.pose_graph.trajectory_metrics import write_tum


def _solve_then_verify(capsys, problem: Path, out: Path, *extra: object) -> str:  # type: ignore[no-untyped-def]
    code, stdout, err = run_cli(capsys, "solve", problem, *extra, "--output", out)
    assert code == 0, err
    assert f"wrote {out}" in stdout
    code, stdout, err = run_cli(capsys, "verify", problem, out, *extra)
    print(stdout)
    assert code == 0, stdout + err
    assert "verdict: optimal" in stdout
    return stdout


@pytest.mark.parametrize("suffix", [".g2o", ".npz"])
def test_solve_output_verifies_optimal_with_landmarks(capsys, tmp_path: Path, suffix: str) -> None:  # type: ignore[no-untyped-def]
    stdout = _solve_then_verify(
        capsys, data_path("simulation-pose-landmark.g2o"), tmp_path / f"e{suffix}"
    )
    assert "estimate holds full double precision" in stdout


@pytest.mark.parametrize("suffix", [".g2o", ".tum", ".txt", ".npz"])
def test_solve_output_verifies_optimal_pose_only(capsys, tmp_path: Path, suffix: str) -> None:  # type: ignore[no-untyped-def]
    _solve_then_verify(capsys, data_path("intel-sesync.g2o"), tmp_path / f"e{suffix}")


@pytest.mark.parametrize("name", ["w100.graph", "noisyToyGraph.txt", "manhattanOlson3500.txt"])
def test_solve_output_verifies_optimal_on_other_formats(capsys, tmp_path: Path, name: str) -> None:  # type: ignore[no-untyped-def]
    fmt, ignore, _ = spec(name)
    extra: list[object] = ["--format", fmt] + (["--ignore-tags", *ignore] if ignore else [])
    _solve_then_verify(capsys, data_path(name), tmp_path / "e.npz", *extra)


@pytest.mark.parametrize("name", ["2d_linear", "2d_linear_loop", "2d_nonlinear"])
@pytest.mark.parametrize("suffix", [".npz", ".npy", ".csv"])
def test_course_solve_output_verifies_optimal(
    capsys, tmp_path: Path, name: str, suffix: str
) -> None:  # type: ignore[no-untyped-def]
    _solve_then_verify(capsys, course_path(name), tmp_path / f"x{suffix}")


def test_g2o_convention_output_is_optimal_only_in_g2o_convention(capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    problem, out = data_path("intel-freiburg.g2o"), tmp_path / "g2o.npz"
    code, _, err = run_cli(capsys, "solve", problem, "--convention", "g2o", "--output", out)
    assert code == 0, err
    code, stdout, _ = run_cli(capsys, "verify", problem, out, "--convention", "g2o")
    assert code == 0, stdout
    code, stdout, _ = run_cli(capsys, "verify", problem, out)
    print(stdout)
    assert code == 1
    assert "verdict: not converged: one more Gauss-Newton step would lower chi2 by" in stdout


def test_perturbed_course_estimate_exit_1_and_json(capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    problem, out = course_path("2d_linear"), tmp_path / "x.npz"
    code, _, err = run_cli(capsys, "solve", problem, "--output", out)
    assert code == 0, err
    with np.load(out) as data:
        x, traj, landmarks = data["x"].copy(), data["traj"], data["landmarks"]
    np.testing.assert_array_equal(x[: traj.size], traj.ravel())
    np.testing.assert_array_equal(x[traj.size :], landmarks.ravel())
    x[2 * 17] += 0.3  # pose 17, x
    bad = tmp_path / "bad.npy"
    np.save(bad, x)
    report = tmp_path / "verify.json"
    code, stdout, err = run_cli(capsys, "verify", problem, bad, "--json", report)
    assert code == 1, stdout + err
    doc = json.loads(report.read_text())
    assert doc["schema"] == "slam-xcheck.verify/1"
    assert doc["verdict"] == "not converged"
    assert doc["differences"]["worst"][0] == {
        "kind": "pose",
        "id": 17,
        "position": pytest.approx(0.3, abs=1e-6),
        "heading": None,
    }
    # linear model: the Gauss-Newton step lands on the optimum, so its decrease is the gap
    np.testing.assert_allclose(doc["predicted_decrease"], doc["gap"], rtol=1e-6)
    rule = doc["rule"]
    assert [c["name"] for c in rule["criteria"]] == [
        "optimality",
        "reference optimality",
        "separation",
        "cost",
    ]
    assert rule["criteria"][0]["result"] == "FAIL"
    np.testing.assert_allclose(rule["decrement"] ** 2, doc["predicted_decrease"], rtol=1e-12)
    assert rule["decrement"] > rule["optimality_tolerance"]
    np.testing.assert_allclose(
        rule["optimality_tolerance"], rule["resolution"] + rule["file_rounding"], rtol=1e-12
    )
    assert 0 < rule["file_rounding"] < rule["resolution"], "a binary file: rounding of ulps"
    # linear model: the step from the estimate reaches the optimum, so s = λ
    np.testing.assert_allclose(rule["separation"], rule["decrement"], rtol=1e-6)
    assert doc["precision"]["rounding"] == rule["file_rounding"]


def test_report_folder(capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    problem, out = data_path("intel-sesync.g2o"), tmp_path / "e.tum"
    assert run_cli(capsys, "solve", problem, "--output", out)[0] == 0
    code, stdout, err = run_cli(capsys, "verify", problem, out, "--report", tmp_path / "rep")
    assert code == 0, err
    assert (tmp_path / "rep" / "verify.txt").read_text().strip() in stdout
    for row in ("optimality", "reference optimality", "separation", "cost"):
        assert f"\n  {row} " in stdout, row
    assert json.loads((tmp_path / "rep" / "verify.json").read_text())["verdict"] == "optimal"


@pytest.mark.parametrize(
    ("lines", "fragments"),
    [
        (lambda v: v[:-1], ["pose id 1727 of the problem is missing from the estimate"]),
        (lambda v: [*v, "VERTEX_SE2 5000 0 0 0"], ["e.g2o:1729: pose id 5000 is not a pose"]),
        (lambda v: [*v, "VERTEX_XY 5000 0 0"], ["e.g2o:1729: landmark id 5000 given, but"]),
        (lambda v: [v[0], "VERTEX_SE2 1 nan 0 0", *v[2:]], ["e.g2o:2: pose 1 is not finite"]),
        (
            lambda v: ["VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1", *v[1:]],
            ["e.g2o:1: VERTEX_SE3:QUAT is a 3D"],
        ),
    ],
)
def test_bad_estimates_are_one_line_exit_2(capsys, tmp_path: Path, lines, fragments) -> None:  # type: ignore[no-untyped-def]
    problem, good = data_path("intel-sesync.g2o"), tmp_path / "good.g2o"
    assert run_cli(capsys, "solve", problem, "--output", good)[0] == 0
    vertices = [v for v in good.read_text().splitlines() if v.startswith("VERTEX")]
    bad = tmp_path / "e.g2o"
    bad.write_text("\n".join(lines(vertices)) + "\n")
    code, _, err = run_cli(capsys, "verify", problem, bad, "--json", tmp_path / "r.json")
    assert_one_line_error(code, err, *fragments)
    assert not (tmp_path / "r.json").exists(), "nothing is written on failure"


def test_course_estimate_of_the_wrong_size_is_one_line(capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    bad = tmp_path / "x.csv"
    bad.write_text("1.0\n2.0\n")
    code, _, err = run_cli(capsys, "verify", course_path("2d_linear"), bad)
    assert_one_line_error(code, err, "x.csv: the estimate has 2 values; the problem needs")


@pytest.mark.parametrize("target", ["folder", "missing/e.g2o"])
def test_output_onto_a_folder_or_missing_folder_is_refused_before_work(  # type: ignore[no-untyped-def]
    capsys, tmp_path: Path, target: str
) -> None:
    path = tmp_path / target
    if target == "folder":
        path.mkdir()
    code, stdout, err = run_cli(capsys, "solve", data_path("intel-sesync.g2o"), "--output", path)
    assert_one_line_error(code, err, f"--output {path}")
    assert "chi2" not in stdout, "refused before solving"
    assert list(tmp_path.rglob("*.g2o")) == []


def test_output_format_that_cannot_hold_the_problem_is_refused(capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "e.tum"
    code, stdout, err = run_cli(
        capsys, "solve", data_path("simulation-pose-landmark.g2o"), "--output", out
    )
    assert_one_line_error(code, err, "tum holds poses only", "36 landmarks")
    assert "chi2" not in stdout
    assert not out.exists()


def _evo_numbers(ref: Path, est: Path, delta: int) -> dict[str, dict[str, float]]:
    metrics = client("evo.core.metrics")
    sync = client("evo.core.sync")
    files = client("evo.tools.file_interface")
    r, e = sync.associate_trajectories(
        files.read_tum_trajectory_file(str(ref)), files.read_tum_trajectory_file(str(est))
    )
    out = {}
    for key, relation in (
        ("translation", metrics.PoseRelation.translation_part),
        ("rotation", metrics.PoseRelation.rotation_angle_rad),
    ):
        rpe = metrics.RPE(relation, delta, metrics.Unit.frames, all_pairs=False)
        rpe.process_data((r, e))
        out[f"rpe_{key}"] = rpe.get_all_statistics()
    e.align(r, correct_scale=False)
    for key, relation in (
        ("translation", metrics.PoseRelation.translation_part),
        ("rotation", metrics.PoseRelation.rotation_angle_rad),
    ):
        ape = metrics.APE(relation)
        ape.process_data((r, e))
        out[f"ate_{key}"] = ape.get_all_statistics()
    return out


def test_ground_truth_graph_numbers_equal_evo(capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """manhattanOlson3500 against its ground-truth graph: the JSON's ATE/RPE are evo's on the
    TUM files of the estimate and of the chained ground truth."""
    from native import io
    from native.pose_graph.initialization import chain_poses

    problem = data_path("manhattanOlson3500.txt")
    truth_file = data_path("manhattanOlson3500_groundtruth.txt")
    est = tmp_path / "est.tum"
    assert run_cli(capsys, "solve", problem, "--format", "isam", "--output", est)[0] == 0
    report = tmp_path / "v.json"
    code, stdout, err = run_cli(
        capsys, "verify", problem, est, "--format", "isam", "--ground-truth", truth_file,
        "--delta", "10", "--json", report,
    )  # fmt: skip
    print(stdout)
    assert code == 0, err
    assert "ATE translation [m]" in stdout
    ours = json.loads(report.read_text())["trajectory"]
    ref = write_tum(tmp_path / "ref.tum", chain_poses(io.read(truth_file, "isam")))
    theirs = _evo_numbers(ref, est, 10)
    for metric, stats in theirs.items():
        for s in ("rmse", "mean", "median", "std", "min", "max"):
            np.testing.assert_allclose(
                ours[metric][s], stats[s], rtol=1e-9, atol=1e-12, err_msg=f"{metric} {s}"
            )


def test_solve_json_carries_ate_rpe_equal_to_evo_and_to_the_table(capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """``solve --ground-truth --json``: each run's ATE/RPE at full precision, evo's numbers on
    the TUM files of the estimate and of the chained ground truth, and the printed table's
    (4 digits) when rounded as it prints them."""
    from native import io
    from native.pose_graph.initialization import chain_poses

    problem = data_path("manhattanOlson3500.txt")
    truth_file = data_path("manhattanOlson3500_groundtruth.txt")
    est, doc = tmp_path / "est.tum", tmp_path / "solve.json"
    code, stdout, err = run_cli(
        capsys, "solve", problem, "--format", "isam", "--output", est, "--json", doc,
        "--ground-truth", truth_file, "--delta", "10",
    )  # fmt: skip
    print(stdout)
    assert code == 0, err
    (result,) = json.loads(doc.read_text())["results"]
    ours = result["trajectory"]
    assert ours["delta"] == 10
    ref = write_tum(tmp_path / "ref.tum", chain_poses(io.read(truth_file, "isam")))
    theirs = _evo_numbers(ref, est, 10)
    rows = {
        "ate_translation": "ATE translation [m]",
        "ate_rotation": "ATE rotation [rad]",
        "rpe_translation": "RPE translation [m], delta 10",
        "rpe_rotation": "RPE rotation [rad], delta 10",
    }
    for metric, stats in theirs.items():
        printed = next(line for line in stdout.splitlines() if rows[metric] in line)
        figures = printed.split(rows[metric])[1].split()
        for k, s in enumerate(("rmse", "mean", "median", "std", "min", "max")):
            np.testing.assert_allclose(
                ours[metric][s], stats[s], rtol=1e-9, atol=1e-12, err_msg=f"{metric} {s}"
            )
            assert f"{ours[metric][s]:.4g}" == figures[k], (metric, s, printed)
        assert ours[metric]["n"] == int(figures[6])


def test_ground_truth_of_a_course_file_and_tum(capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    problem = course_path("2d_nonlinear")
    code, stdout, err = run_cli(capsys, "solve", problem, "--ground-truth", "--delta", "3")
    assert code == 0, err
    assert "RPE translation [m], delta 3" in stdout
    est = tmp_path / "e.tum"
    assert run_cli(capsys, "solve", data_path("intel-sesync.g2o"), "--output", est)[0] == 0
    report = tmp_path / "v.json"
    code, _, err = run_cli(
        capsys,
        "verify",
        data_path("intel-sesync.g2o"),
        est,
        "--ground-truth",
        est,
        "--json",
        report,
    )
    assert code == 0, err
    trajectory = json.loads(report.read_text())["trajectory"]
    assert trajectory["ate_translation"]["max"] < 1e-9, "an estimate against itself"
    assert trajectory["rpe_rotation"]["n"] == 1727


def test_options_that_do_not_apply_are_one_line(capsys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    x = tmp_path / "x.npz"
    assert run_cli(capsys, "solve", course_path("2d_linear"), "--output", x)[0] == 0
    code, _, err = run_cli(capsys, "verify", course_path("2d_linear"), x, "--convention", "g2o")
    assert_one_line_error(code, err, "--convention applies to pose graphs")
    e = tmp_path / "e.npz"
    assert run_cli(capsys, "solve", data_path("intel-sesync.g2o"), "--output", e)[0] == 0
    code, _, err = run_cli(capsys, "verify", data_path("intel-sesync.g2o"), e, "--model", "linear")
    assert_one_line_error(code, err, "--model applies to course datasets")
    code, _, err = run_cli(capsys, "verify", data_path("intel-sesync.g2o"), x)
    assert_one_line_error(code, err, "an npz estimate needs 'poses'", "a course state")
    code, _, err = run_cli(capsys, "verify", data_path("intel-sesync.g2o"), e, "--json", tmp_path)
    assert_one_line_error(code, err, f"--json {tmp_path}: it is a folder")
