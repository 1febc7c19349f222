"""Gauss-Newton on the course's ``2d_nonlinear.npz``: convergence, every course solver, an
independent `scipy.optimize.least_squares` oracle, accuracy, and the course-style CLI."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
from conftest import course_path

from compare.cli import main as slam_xcheck_main
from native import load
from native.course.linearization import linearize, whitened_residual
from native.figures.summary import rmse
from native.nonlinear import main as nonlinear_main
from native.solvers.gauss_newton import GaussNewtonConfig, gauss_newton
from native.solvers.registry import COURSE_METHODS, available_methods

SOLVER_STATE_ATOL = 1e-9
"""Every solver takes the same Gauss-Newton steps up to rounding (~1e-12 m per step here)."""

ORACLE_COST_RTOL = 1e-9
"""Final cost vs `scipy.optimize.least_squares` (issue requirement); both sit at the same
minimum, where the cost is flat to second order."""

ORACLE_STATE_ATOL = 1e-8
"""State vs the oracle [m]. The oracle runs to the minimum; our default cost test stops with
the next Gauss-Newton step still to take: measured 4.5e-10 m from the oracle on
2d_nonlinear, 2.4e-9 m on data/sim_bearing_range (whose next step is 2.4e-9 m)."""

RMSE_SIGMA_FACTOR = 3.0
"""RMSE against ground truth must stay below this multiple of the RMS standard deviation
predicted by the Gauss-Newton covariance ``(A^T A)^{-1}`` (pose 0 held fixed, as the prior
fixes it at the optimum). A broken model (unwrapped bearings, a wrong Jacobian) is off by
metres; a correct one lands near 1x (measured 0.64x poses, 0.71x landmarks)."""


@pytest.fixture(scope="module")
def dataset():
    """``2d_nonlinear`` loaded once (the file is fetched like `nonlinear_course_file`)."""
    return load(course_path("2d_nonlinear"))


@pytest.fixture(scope="module")
def reference(dataset):
    result = gauss_newton(dataset, method="lu_colamd")
    assert result.converged, result.notes
    return result


@pytest.mark.parametrize("method", COURSE_METHODS)
def test_every_course_solver_reaches_the_same_optimum(dataset, reference, method: str) -> None:
    if method not in available_methods():
        pytest.skip(f"{method} is not installed here")
    result = gauss_newton(dataset, method=method)
    assert result.converged, result.notes
    assert result.iterations == reference.iterations
    error = np.abs(result.state - reference.state).max()
    print(f"{method}: max |x - x_lu_colamd| = {error:.3g} m after {result.iterations} iterations")
    np.testing.assert_allclose(result.state, reference.state, rtol=0, atol=SOLVER_STATE_ATOL)
    assert result.cost == pytest.approx(reference.cost, rel=1e-12)


def test_cost_trace_never_increases(reference) -> None:
    assert all(r.accepted for r in reference.trace)
    costs = [r.cost_before for r in reference.trace] + [reference.cost]
    assert all(b <= a for a, b in itertools.pairwise(costs)), costs
    for prev, nxt in zip(reference.trace, reference.trace[1:], strict=False):
        assert nxt.cost_before == prev.cost_after
    assert reference.trace[-1].cost_after == reference.cost


def test_levenberg_marquardt_reaches_the_same_optimum(dataset, reference) -> None:
    result = gauss_newton(dataset, config=GaussNewtonConfig(lm=True))
    assert result.converged, result.notes
    np.testing.assert_allclose(result.state, reference.state, rtol=0, atol=SOLVER_STATE_ATOL)


def _oracle(path: Path) -> scipy.optimize.OptimizeResult:
    """The same problem written from the raw file, solved by MINPACK's Levenberg-Marquardt.

    Independent of `native` beyond reading the file: its own whitening (scipy.linalg.sqrtm),
    angle wrap (complex exponential), residuals and course-style Jacobian; started at the
    ground truth.
    """
    raw = np.load(path)
    odom, obs = raw["odom"], raw["observations"]
    n_poses = len(raw["gt_traj"])
    w_odom = np.linalg.inv(scipy.linalg.sqrtm(raw["sigma_odom"]).real)
    w_obs = np.linalg.inv(scipy.linalg.sqrtm(raw["sigma_landmark"]).real)
    pose, landmark = obs[:, 0].astype(int), obs[:, 1].astype(int)
    n_obs = len(obs)

    def unpack(x):
        return x[: 2 * n_poses].reshape(-1, 2), x[2 * n_poses :].reshape(-1, 2)

    def residual(x):
        poses, lms = unpack(x)
        e_odom = (odom - (poses[1:] - poses[:-1])) @ w_odom.T
        delta = lms[landmark] - poses[pose]
        e_bearing = np.angle(np.exp(1j * (obs[:, 2] - np.arctan2(delta[:, 1], delta[:, 0]))))
        e_range = obs[:, 3] - np.hypot(delta[:, 0], delta[:, 1])
        e_obs = np.column_stack([e_bearing, e_range]) @ w_obs.T
        return np.concatenate([-poses[0], e_odom.ravel(), e_obs.ravel()])

    def jacobian(x):
        poses, lms = unpack(x)
        J = np.zeros((2 * n_poses + 2 * n_obs, x.size))
        J[0:2, 0:2] = -np.eye(2)
        for t in range(n_poses - 1):
            J[2 + 2 * t : 4 + 2 * t, 2 * t : 2 * t + 4] = w_odom @ np.hstack(
                [np.eye(2), -np.eye(2)]
            )
        for k in range(n_obs):
            dx, dy = lms[landmark[k]] - poses[pose[k]]
            q = dx * dx + dy * dy
            d = np.sqrt(q)
            dh = np.array([[dy / q, -dx / q, -dy / q, dx / q], [-dx / d, -dy / d, dx / d, dy / d]])
            block = -w_obs @ dh  # d(z - h)/dx
            rows = slice(2 * n_poses + 2 * k, 2 * n_poses + 2 * k + 2)
            J[rows, 2 * pose[k] : 2 * pose[k] + 2] = block[:, :2]
            lc = 2 * n_poses + 2 * landmark[k]
            J[rows, lc : lc + 2] = block[:, 2:]
        return J

    start = np.concatenate([raw["gt_traj"].ravel(), raw["gt_landmarks"].ravel()])
    return scipy.optimize.least_squares(
        residual, start, jac=jacobian, method="lm", ftol=1e-15, xtol=1e-15, gtol=1e-15
    )


def test_final_cost_matches_least_squares_oracle(dataset, reference) -> None:
    oracle = _oracle(dataset.path)
    assert oracle.success, oracle.message
    oracle_cost = 2.0 * oracle.cost  # scipy's cost is half the sum of squares
    print(
        f"cost: native {reference.cost:.15g}, least_squares {oracle_cost:.15g} "
        f"(rel {abs(reference.cost - oracle_cost) / oracle_cost:.2g}); "
        f"max |x - x_oracle| = {np.abs(reference.state - oracle.x).max():.2g} m"
    )
    assert reference.cost == pytest.approx(oracle_cost, rel=ORACLE_COST_RTOL)
    np.testing.assert_allclose(reference.state, oracle.x, rtol=0, atol=ORACLE_STATE_ATOL)


def test_rmse_within_predicted_uncertainty(dataset, reference) -> None:
    A, _ = linearize(dataset, reference.state)
    information = (A.T @ A).toarray()[2:, 2:]  # pose 0 fixed
    covariance = np.linalg.inv(information)
    n_pose_cols = 2 * (dataset.n_poses - 1)
    predicted_poses = np.sqrt(np.trace(covariance[:n_pose_cols, :n_pose_cols]) / dataset.n_poses)
    predicted_lms = np.sqrt(np.trace(covariance[n_pose_cols:, n_pose_cols:]) / dataset.n_landmarks)
    rmse_poses = rmse(reference.trajectory, dataset.gt_traj)
    rmse_lms = rmse(reference.landmarks, dataset.gt_landmarks)
    print(
        f"RMSE poses {rmse_poses:.4f} m (predicted {predicted_poses:.4f}), "
        f"landmarks {rmse_lms:.4f} m (predicted {predicted_lms:.4f})"
    )
    assert rmse_poses < RMSE_SIGMA_FACTOR * predicted_poses
    assert rmse_lms < RMSE_SIGMA_FACTOR * predicted_lms


def test_course_file_needs_wrapping(dataset, reference) -> None:
    """The file stores bearings below -pi; at the optimum every wrapped residual is small."""
    assert np.sum(dataset.measurements[:, 0] < -np.pi) > 0
    b = whitened_residual(dataset, reference.state)[2 * dataset.n_poses :].reshape(-1, 2)
    sigma_bearing = np.sqrt(dataset.sigma_landmark[0, 0])
    print(f"largest |whitened bearing residual| {np.abs(b[:, 0]).max():.3g}")
    assert np.abs(b[:, 0]).max() < 6.0  # whitened: 6 sigma; an unwrapped one is 2 pi / sigma
    assert 2 * np.pi / sigma_bearing > 100


def test_course_cli_prints_trace_and_table_and_writes_figures(
    dataset, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = nonlinear_main(
        [str(dataset.path), "--method", "lu_colamd", "default", "--plot", str(tmp_path)]
    )
    out = capsys.readouterr().out
    assert code == 0, out
    assert "Applying lu_colamd" in out
    assert "Applying default" in out
    assert "converged: " in out
    assert "native:gn/lu_colamd" in out
    assert "RMSE poses" in out
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs == [
        "2d_nonlinear_cost.png",
        "2d_nonlinear_gn_default_before_after.png",
        "2d_nonlinear_gn_lu_colamd_before_after.png",
    ]
    assert all((tmp_path / p).stat().st_size > 10_000 for p in pngs)


def test_course_cli_bad_file_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "broken_nonlinear.npz"
    bad.write_bytes(b"not a zip")
    code = nonlinear_main([str(bad)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1, err
    assert "Traceback" not in err
    assert bad.name in err
    assert "npz" in err.split(bad.name, 1)[1]


def test_slam_xcheck_solve_bearing_range_runs_gauss_newton(
    dataset, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    methods = ["lu_colamd", *[m for m in ("qr_colamd",) if m in available_methods()]]
    json_path, plot_dir = tmp_path / "out.json", tmp_path / "figures"
    argv = ["solve", str(dataset.path), "--model", "bearing_range", "--method", *methods]
    code = slam_xcheck_main([*argv, "--plot", str(plot_dir), "--json", str(json_path)])
    out = capsys.readouterr().out
    assert code == 0, out
    for method in methods:
        assert f"native:gn/{method}: 6 iteration(s), final cost 1555.18964" in out, out
        assert (plot_dir / f"2d_nonlinear_gn_{method}_before_after.png").is_file()
    assert "RMSE poses" in out
    assert (plot_dir / "2d_nonlinear_cost.png").is_file()
    document = json.loads(json_path.read_text())
    for entry, method in zip(document["results"], methods, strict=True):
        assert entry["method"] == f"gn/{method}"
        assert entry["converged"] is True
        assert entry["iterations"] == len(entry["trace"]) == 6
        assert {"linearize", "solve", "total"} <= set(entry["timings"])
        state = np.concatenate([np.ravel(entry["trajectory"]), np.ravel(entry["landmarks"])])
        recomputed = float(np.sum(whitened_residual(dataset, state) ** 2))
        assert entry["cost"] == pytest.approx(recomputed, rel=1e-12)
        assert entry["rmse_poses"] == pytest.approx(
            rmse(np.array(entry["trajectory"]), dataset.gt_traj)
        )


def test_slam_xcheck_solve_linear_through_gauss_newton_is_one_step(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = course_path("2d_linear_loop")
    json_path = tmp_path / "out.json"
    code = slam_xcheck_main(["solve", str(path), "--gauss-newton", "--json", str(json_path)])
    out = capsys.readouterr().out
    assert code == 0, out
    entry = json.loads(json_path.read_text())["results"][0]
    assert entry["method"] == "gn/lu_colamd"
    assert entry["iterations"] == 1
    assert entry["converged"] is True


def test_slam_xcheck_solve_bad_max_iterations_is_one_line(
    dataset, capsys: pytest.CaptureFixture[str]
) -> None:
    code = slam_xcheck_main(["solve", str(dataset.path), "--max-iterations", "0"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1, err
    assert "--max-iterations" in err


def test_committed_bearing_range_dataset_matches_least_squares_oracle() -> None:
    """The project's own bearing-range file has correlated, anisotropic covariances."""
    path = Path(__file__).resolve().parents[1] / "data" / "sim_bearing_range.npz"
    sim = load(path)
    assert sim.model == "bearing_range"
    assert sim.sigma_landmark[0, 1] != 0.0
    reference = gauss_newton(sim, method="lu_colamd")
    assert reference.converged, reference.notes
    for method in ("default", "lu", *[m for m in ("qr_colamd",) if m in available_methods()]):
        other = gauss_newton(sim, method=method)
        np.testing.assert_allclose(other.state, reference.state, rtol=0, atol=SOLVER_STATE_ATOL)
    oracle = _oracle(path)
    assert oracle.success, oracle.message
    print(
        f"{sim.name}: cost {reference.cost:.15g} vs {2 * oracle.cost:.15g}, "
        f"max |x - x_oracle| {np.abs(reference.state - oracle.x).max():.2g} m"
    )
    assert reference.cost == pytest.approx(2.0 * oracle.cost, rel=ORACLE_COST_RTOL)
    np.testing.assert_allclose(reference.state, oracle.x, rtol=0, atol=ORACLE_STATE_ATOL)
