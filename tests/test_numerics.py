"""Valid input at the edge of double precision: the right kind of failure, warnings, and
tolerances that scale with the magnitudes involved (issue 15, item 3).

- a factorization that fails on a valid dataset is exit code 4 with one line naming the
  dataset, the solver, the estimated condition number and which family still works;
- ``solve`` warns when the normal equations lose digits that QR keeps;
- bearings stored far from their wrapped value (allowed) are judged with their rounding;
  bearings whose angle has lost its precision are refused as bad input.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers import random_linear_arrays, run_cli, tiny_dataset, write_npz

from compare import run_matrix
from compare.checks.linearization import compare_linearization, rhs_rounding
from native.course.linearization import linearize
from native.schema.dataset import MAX_BEARING_MAGNITUDE, DatasetError, from_arrays, load
from native.solvers.conditioning import digits_kept, normal_equations_warning
from slam_gtsam import GtsamConfig, linearize_factors


def _write(tmp_path: Path, name: str, **changes: np.ndarray) -> Path:
    arrays = random_linear_arrays(np.random.default_rng(1))
    arrays.update(changes)
    return write_npz(tmp_path / f"{name}_linear.npz", arrays)


def _one_line_exit_4(code: int, err: str, *fragments: str) -> str:
    assert code == 4, err
    lines = err.strip().splitlines()
    assert "Traceback" not in err
    line = lines[-1]
    assert line.startswith("slam-xcheck: cannot solve reliably: "), line
    for fragment in fragments:
        assert fragment in line, line
    return line


def test_singular_normal_equations_are_exit_4_naming_solver_and_remedy(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """σ = diag(1e-4, 1.1e-18): valid (SPD) but AᵀA is singular in double precision."""
    path = _write(tmp_path, "ill", sigma_landmark=np.diag([1e-4, 1.1e-18]))
    code, _, err = run_cli(capsys, "solve", path, "--method", "lu")
    line = _one_line_exit_4(code, err, "ill_linear", "SuperLU (NATURAL)", "qr_colamd")
    assert line.count("ill_linear") == 1


def test_solve_warns_when_the_normal_equations_lose_digits_qr_keeps(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _write(
        tmp_path, "tiny_sigma", sigma_odom=1e-9 * np.eye(2), sigma_landmark=1e-9 * np.eye(2)
    )
    code, _, err = run_cli(capsys, "solve", path, "--method", "cholmod", "qr_colamd")
    assert code == 0, err
    warning = [line for line in err.splitlines() if "warning" in line]
    assert len(warning) == 1, err
    assert "cond(AᵀA) ≈ 8.9e+10" in warning[0]
    assert "trust the QR estimate" in warning[0]
    code, _, err = run_cli(capsys, "solve", path, "--method", "qr_colamd")
    assert code == 0
    assert "warning" not in err  # QR alone: nothing to warn about


def test_gtsam_elimination_failure_on_valid_input_is_exit_4_with_the_condition_number(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _write(
        tmp_path, "tiny_sigma", sigma_odom=1e-9 * np.eye(2), sigma_landmark=1e-9 * np.eye(2)
    )
    code, _, err = run_cli(capsys, "compare", path, "--methods", "qr_colamd")
    _one_line_exit_4(
        code, err, "tiny_sigma_linear", "GTSAM", "cond(AᵀA) = 8.9e+10", "multifrontal_qr"
    )


def test_digits_kept_and_the_warning_threshold() -> None:
    assert digits_kept(1.0) == pytest.approx(15.65, abs=0.01)
    assert digits_kept(1e20) == 0.0
    assert normal_equations_warning(1e3) is None  # 1e6 for AᵀA: ~10 digits left
    assert normal_equations_warning(1e6) is not None  # 1e12: ~4 digits
    assert "could not be estimated" in (normal_equations_warning(float("nan")) or "")


@pytest.fixture(scope="module")
def far_bearings():
    """A bearing-range dataset whose bearings are stored as b + 2π·159155 (~1e6 rad)."""
    dataset = tiny_dataset("bearing_range", np.random.default_rng(7))
    arrays = {**dataset.to_npz_dict()}
    observations = arrays["observations"].copy()
    observations[:, 2] += 2 * np.pi * 159155
    arrays["observations"] = observations
    return dataset, from_arrays(arrays, "bearing_range", name="far_bearings")


def test_far_bearings_carry_rounding_and_the_check_allows_exactly_that(far_bearings) -> None:
    near, far = far_bearings
    x = far.gt_state
    A, b = linearize(far, x)
    blocks = linearize_factors(far, x)
    rounding = rhs_rounding(far)
    assert rounding[1 + far.n_odometry :].min() > 1e6 * np.finfo(float).eps  # |z| ~ 1e6
    assert not compare_linearization(A, b, blocks).passed  # ~4e-9 of pure rounding
    assert compare_linearization(A, b, blocks, rounding=rounding).passed
    # The allowance is the rounding, not a blanket tolerance: a real change still shows.
    b_wrong = b.copy()
    b_wrong[-1] += 1e-3
    assert not compare_linearization(A, b_wrong, blocks, rounding=rounding).passed
    # The same measurements stored wrapped need no allowance at all.
    A0, b0 = linearize(near, x)
    assert compare_linearization(A0, b0, linearize_factors(near, x)).passed


def test_far_bearings_agree_across_the_matrix(far_bearings) -> None:
    _, far = far_bearings
    matrix = run_matrix(far, ("cholmod", "qr_colamd"), (GtsamConfig(),))
    assert matrix.linearization is not None
    assert matrix.linearization.passed, matrix.linearization.pretty_str()
    assert matrix.passed, matrix.pretty_str()


def test_bearings_whose_angle_lost_its_precision_are_refused(tmp_path: Path) -> None:
    dataset = tiny_dataset("bearing_range", np.random.default_rng(8))
    arrays = {**dataset.to_npz_dict()}
    observations = arrays["observations"].copy()
    observations[3, 2] = 2.5 * MAX_BEARING_MAGNITUDE
    arrays["observations"] = observations
    path = write_npz(tmp_path / "huge_nonlinear.npz", arrays)
    with pytest.raises(DatasetError, match=r"bearing 2.5e\+09 rad in row 3 is beyond ±1e\+09 rad"):
        load(path)
