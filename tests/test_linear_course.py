"""``native.linear``: `solve_linear` and the course-compatible ``python -m native.linear``."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, course_path
from helpers import random_linear_dataset

from native.benchmark import course_style_build
from native.benchmark import main as benchmark_main
from native.course.linear_system import build_linear_system
from native.figures.summary import TimingStats, rmse, solve_table
from native.linear import main, solve_linear
from native.schema.dataset import save
from native.solvers import registry as solvers

COST_RTOL = 1e-12
"""The cost is recomputed from the same A, b and x: only summation order differs."""


@pytest.fixture
def small_dataset():
    return random_linear_dataset(np.random.default_rng(0), n_poses=10, n_landmarks=5)


@pytest.fixture
def small_file(tmp_path: Path, small_dataset) -> Path:
    return save(small_dataset, tmp_path / "small.npz")


def test_solve_linear_result(small_dataset) -> None:
    result, seconds = solve_linear(small_dataset, "lu_colamd", repeats=3)
    assert len(seconds) == 3
    assert result.label == "native:lu_colamd"
    assert result.trajectory.shape == (small_dataset.n_poses, 2)
    assert result.landmarks.shape == (small_dataset.n_landmarks, 2)
    A, b = build_linear_system(small_dataset)
    residual = A @ result.state - b
    np.testing.assert_allclose(result.cost, residual @ residual, rtol=COST_RTOL)
    assert {"build", "normal_equations", "factorize", "solve", "total"} <= set(result.timings)
    # Each repeat's total is its build plus its solver time, so the medians are ordered.
    assert result.timings["total"] >= result.timings["build"]
    assert result.timings["total"] >= np.median(seconds)
    assert result.factor_nnz == result.factor.nnz
    assert result.notes == ("factor U: LU of A^T A",)


def test_solve_linear_refuses_bad_arguments(small_dataset) -> None:
    with pytest.raises(ValueError, match="repeats"):
        solve_linear(small_dataset, "lu", repeats=0)
    with pytest.raises(ValueError, match="unknown solver"):
        solve_linear(small_dataset, "svd")


def test_odom_prior_leaves_estimate_unchanged(small_dataset) -> None:
    """The prior residual is zero at the optimum, so its weight cannot move the estimate."""
    unit, _ = solve_linear(small_dataset, "lu_colamd", prior="unit")
    odom, _ = solve_linear(small_dataset, "lu_colamd", prior="odom")
    np.testing.assert_allclose(odom.state, unit.state, rtol=0, atol=1e-10)
    np.testing.assert_allclose(odom.cost, unit.cost, rtol=1e-10)


def test_course_output_lines(small_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main([str(small_file), "--method", "lu", "lu_colamd", "--repeats", "2"])
    out = capsys.readouterr().out
    assert code == 0
    assert "Applying lu\n" in out
    assert re.search(r"^lu_colamd takes [0-9.e-]+s on average$", out, re.MULTILINE), out
    assert "BLAS threads: 1" in out
    assert "native:lu_colamd" in out


def test_figures_only_when_asked(
    small_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plot_dir = tmp_path / "figs"
    assert main([str(small_file), "--method", "lu"]) == 0
    assert not plot_dir.exists()
    assert main([str(small_file), "--method", "lu", "--plot", str(plot_dir)]) == 0
    assert sorted(p.name for p in plot_dir.iterdir()) == ["estimate.png", "spy_native_lu.png"]
    capsys.readouterr()


@pytest.mark.parametrize(
    ("argv_tail", "fragment"),
    [(["--method", "cholesky"], "'cholesky'"), (["--repeats", "0"], "--repeats")],
    ids=["unknown_method", "zero_repeats"],
)
def test_bad_arguments_one_line(
    small_file: Path, capsys: pytest.CaptureFixture[str], argv_tail: list[str], fragment: str
) -> None:
    assert main([str(small_file), *argv_tail]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert fragment in err


def test_missing_file_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path / "nowhere_linear.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "no such file" in err


def test_module_runs_as_script(small_file: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "native.linear", str(small_file), "--method", "qr_colamd", "lu"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        cwd=REPO,
    )
    if not solvers.is_available("qr_colamd"):
        assert proc.returncode == 2
        assert "pip install sparseqr" in proc.stderr
        return
    assert proc.returncode == 0, proc.stderr
    assert "qr_colamd takes" in proc.stdout


def test_course_command_on_loop_file(capsys: pytest.CaptureFixture[str]) -> None:
    """The course's own method list, as its linear.py takes it."""
    path = course_path("2d_linear_loop")
    methods = [m for m in solvers.COURSE_METHODS if solvers.is_available(m)]
    assert main([str(path), "--method", *methods, "--repeats", "1"]) == 0
    out = capsys.readouterr().out
    for method in methods:
        assert f"{method} takes" in out


def test_rmse_of_known_offsets() -> None:
    truth = np.zeros((4, 2))
    estimate = np.array([[3.0, 4.0], [0.0, 0.0], [0.0, 5.0], [-5.0, 0.0]])  # distances 5,0,5,5
    np.testing.assert_allclose(rmse(estimate, truth), np.sqrt(75.0 / 4.0), rtol=1e-15)
    with pytest.raises(ValueError, match=r"\(n, 2\)"):
        rmse(estimate, truth[:3])


def test_timing_stats() -> None:
    stats = TimingStats.of([0.3, 0.1, 0.2, 0.5])
    assert (stats.median, stats.minimum, stats.maximum, stats.repeats) == (0.25, 0.1, 0.5, 4)
    with pytest.raises(ValueError, match="at least one sample"):
        TimingStats.of([])


def test_solve_table_rows(small_dataset) -> None:
    results, seconds = [], {}
    for method in ("lu", "default"):
        result, samples = solve_linear(small_dataset, method, repeats=2)
        results.append(result)
        seconds[result.label] = samples
    table = solve_table(small_dataset, results, seconds)
    lines = table.splitlines()
    assert lines[0].startswith(small_dataset.name)
    assert "2 repeat(s)" in lines[0]
    assert lines[1].split()[0] == "method"
    lu_row = next(line for line in lines if line.startswith("native:lu "))
    cells = lu_row.split()
    assert int(cells[4]) == results[0].factor_nnz
    np.testing.assert_allclose(float(cells[5]), results[0].cost, rtol=1e-9)
    np.testing.assert_allclose(
        float(cells[6]), rmse(results[0].trajectory, small_dataset.gt_traj), atol=1e-6
    )
    default_row = next(line for line in lines if line.startswith("native:default"))
    assert default_row.split()[4] == "-"


def test_benchmark_baseline_builds_the_same_system(small_dataset) -> None:
    A_course, b_course = course_style_build(small_dataset)
    A, b = build_linear_system(small_dataset)
    np.testing.assert_allclose(A_course.toarray(), A.toarray(), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b_course, b, rtol=1e-12, atol=1e-12)


def test_benchmark_runs_on_a_small_file(small_file: Path, capsys) -> None:
    assert benchmark_main([str(small_file), "--repeats", "1", "--methods", "lu", "default"]) == 0
    out = capsys.readouterr().out
    assert "speed-up native (median) vs course-style" in out
    assert re.search(r"^lu\s+[0-9.]+\s+[0-9.]+", out, re.MULTILINE), out
    assert "BLAS threads: 1" in out


@pytest.mark.parametrize("module", ["native.linear", "native.nonlinear", "native.simulate"])
def test_course_entry_points_run_without_a_runtime_warning(module: str) -> None:
    """``python -m native.linear`` once warned "found in sys.modules" on every run (the
    package imported its own entry point)."""
    done = subprocess.run(
        [sys.executable, "-W", "error::RuntimeWarning", "-m", module, "--help"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "RuntimeWarning" not in done.stderr
