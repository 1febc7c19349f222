"""``slam-xcheck solve``: the table, the figures, the JSON, and one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import course_path
from helpers import assert_one_line_error, random_linear_arrays, random_linear_dataset, run_cli

from native.course.linear_system import build_linear_system
from native.schema.dataset import load, save
from native.solvers import direct
from native.solvers import registry as solvers

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
COST_RTOL = 1e-12
"""JSON floats round-trip exactly; the recomputed cost differs only by summation order."""


@pytest.fixture
def small_file(tmp_path: Path) -> Path:
    dataset = random_linear_dataset(
        np.random.default_rng(0), n_poses=12, n_landmarks=6, n_observations=40
    )
    return save(dataset, tmp_path / "small.npz")


def test_solve_prints_table_and_writes_figures_and_json(
    small_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plot_dir, json_path = tmp_path / "figures", tmp_path / "out" / "result.json"
    methods = ["lu_colamd", "default", *[m for m in ("qr_colamd",) if solvers.is_available(m)]]
    code, out, err = run_cli(
        capsys,
        "solve",
        small_file,
        "--method",
        *methods,
        "--repeats",
        "2",
        "--plot",
        plot_dir,
        "--json",
        json_path,
    )
    assert code == 0, err
    assert "RMSE poses [m]" in out
    assert "nnz(factor)" in out
    for method in methods:
        assert f"native:{method}" in out

    estimate_png = plot_dir / "estimate.png"
    assert estimate_png.read_bytes().startswith(PNG_SIGNATURE)
    assert (plot_dir / "spy_native_lu_colamd.png").read_bytes().startswith(PNG_SIGNATURE)
    assert not (plot_dir / "spy_native_default.png").exists()  # spsolve has no factor

    document = json.loads(json_path.read_text())
    dataset = load(small_file)
    assert document["dataset"]["n_poses"] == dataset.n_poses
    assert document["repeats"] == 2
    assert [r["method"] for r in document["results"]] == methods
    A, b = build_linear_system(dataset)
    for entry in document["results"]:
        trajectory = np.array(entry["trajectory"])
        landmarks = np.array(entry["landmarks"])
        assert trajectory.shape == (dataset.n_poses, 2)
        assert landmarks.shape == (dataset.n_landmarks, 2)
        x = dataset.layout.join(trajectory, landmarks)
        residual = A @ x - b
        np.testing.assert_allclose(entry["cost"], residual @ residual, rtol=COST_RTOL)
        assert len(entry["seconds"]["samples"]) == 2
        assert entry["seconds"]["min"] <= entry["seconds"]["median"] <= entry["seconds"]["max"]
        assert {"build", "solve", "total"} <= set(entry["timings"])
        assert entry["rmse_poses"] >= 0.0
        assert entry["backend"] == "native"
    by_method = {entry["method"]: entry for entry in document["results"]}
    assert by_method["lu_colamd"]["factor_nnz"] > 0
    assert by_method["default"]["factor_nnz"] is None


def test_solve_methods_agree_on_small_problem(
    small_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    json_path = tmp_path / "r.json"
    methods = [m for m in solvers.METHODS if solvers.is_available(m)]
    code, _, err = run_cli(capsys, "solve", small_file, "--method", *methods, "--json", json_path)
    assert code == 0, err
    entries = json.loads(json_path.read_text())["results"]
    reference = np.array(entries[0]["trajectory"])
    for entry in entries[1:]:
        np.testing.assert_allclose(
            np.array(entry["trajectory"]), reference, rtol=0, atol=1e-9, err_msg=entry["method"]
        )


def test_text_file_named_npz_exits_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "2d_linear_fake.npz"
    bad.write_text("this is not an archive\n")
    code, _, err = run_cli(capsys, "solve", bad)
    assert_one_line_error(code, err, str(bad))


def test_missing_key_exits_2_naming_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    arrays = random_linear_arrays(np.random.default_rng(1))
    del arrays["odom"]
    path = tmp_path / "no_odom_linear.npz"
    np.savez(path, **arrays)
    code, _, err = run_cli(capsys, "solve", path)
    assert_one_line_error(code, err, "odom")


def test_unknown_method_exits_2(small_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run_cli(capsys, "solve", small_file, "--method", "lu", "cholesky")
    assert_one_line_error(code, err, "'cholesky'")


def test_bad_repeats_exits_2(small_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run_cli(capsys, "solve", small_file, "--repeats", "0")
    assert_one_line_error(code, err, "--repeats")


def test_missing_sparseqr_exits_2_saying_what_to_install(
    small_file: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "sparseqr", None)
    code, _, err = run_cli(capsys, "solve", small_file, "--method", "qr")
    assert_one_line_error(code, err, "pip install sparseqr")


def test_pinv_too_large_exits_2(
    small_file: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(direct, "available_memory_bytes", lambda: 10)
    code, _, err = run_cli(capsys, "solve", small_file, "--method", "pinv")
    assert_one_line_error(code, err, "pinv needs dense")


def test_unwritable_json_exits_2(
    small_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, _, err = run_cli(capsys, "solve", small_file, "--json", blocker / "sub" / "r.json")
    assert_one_line_error(code, err, "cannot write")


def test_subprocess_bad_file_no_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "broken_linear.npz"
    bad.write_bytes(b"PK\x03\x04 truncated zip")
    proc = subprocess.run(
        [sys.executable, "-m", "compare", "solve", str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert_one_line_error(proc.returncode, proc.stderr, str(bad))
    assert proc.stdout == ""


def test_course_loop_file_all_course_methods(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The course's method list on 2d_linear_loop (2d_linear is covered in test_solvers)."""
    path = course_path("2d_linear_loop")
    methods = [m for m in (*solvers.COURSE_METHODS, "lu_colamd_manual") if solvers.is_available(m)]
    code, out, err = run_cli(capsys, "solve", path, "--method", *methods, "--plot", tmp_path)
    assert code == 0, err
    assert len([line for line in out.splitlines() if line.startswith("native:")]) == len(methods)
    assert (tmp_path / "estimate.png").is_file()


GTSAM_NATIVE_ATOL = 1e-7
"""GTSAM's direct solve and native LU land within ~1e-9 m of each other on these small
problems (the gauge offset dominates); 1e-7 m leaves room without hiding a real mismatch
(a wrong factor moves estimates by >= 1e-4 m)."""


def test_gtsam_backend_one_result_per_ordering(
    small_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    json_path = tmp_path / "gtsam.json"
    code, out, err = run_cli(
        capsys,
        "solve",
        small_file,
        "--backend",
        "gtsam",
        "--ordering",
        "colamd",
        "metis",
        "natural",
        "--linear-solver",
        "multifrontal_cholesky",
        "sequential_qr",
        "--json",
        json_path,
    )
    assert code == 0, err
    document = json.loads(json_path.read_text())
    labels = [r["method"] for r in document["results"]]
    assert len(labels) == 6, labels
    for label in labels:
        assert f"gtsam:{label}" in out
    dataset = load(small_file)
    A, b = build_linear_system(dataset)
    x_native = solvers.solve(A, b, "lu").x
    for entry in document["results"]:
        assert entry["backend"] == "gtsam"
        x = np.concatenate([np.ravel(entry["trajectory"]), np.ravel(entry["landmarks"])])
        np.testing.assert_allclose(x, x_native, rtol=0, atol=GTSAM_NATIVE_ATOL)
        residual = A @ x - b
        np.testing.assert_allclose(entry["cost"], residual @ residual, rtol=1e-9)


def test_gtsam_backend_bearing_range_optimizers(capsys: pytest.CaptureFixture[str]) -> None:
    data = Path(__file__).resolve().parents[1] / "data" / "sim_bearing_range.npz"
    code, out, err = run_cli(
        capsys, "solve", data, "--backend", "gtsam", "--optimizer", "gn", "lm", "dogleg"
    )
    assert code == 0, err
    for optimizer in ("gn", "lm", "dogleg"):
        assert f"gtsam:{optimizer}/colamd/multifrontal_cholesky" in out


def test_gtsam_backend_rejects_native_flags(
    small_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = run_cli(capsys, "solve", small_file, "--backend", "gtsam", "--method", "lu")
    assert_one_line_error(code, err, "--method", "--optimizer")
    code, _, err = run_cli(capsys, "solve", small_file, "--optimizer", "gn")
    assert_one_line_error(code, err, "--optimizer", "gtsam")


def test_gtsam_backend_direct_on_bearing_range_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    data = Path(__file__).resolve().parents[1] / "data" / "sim_bearing_range.npz"
    code, _, err = run_cli(capsys, "solve", data, "--backend", "gtsam", "--optimizer", "direct")
    assert_one_line_error(code, err, "direct")
