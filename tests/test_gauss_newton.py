"""Initialization, linearization and Gauss-Newton / Levenberg-Marquardt on small datasets."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from native import Dataset, DatasetError, from_arrays, load
from native.course.bearing_range import ZeroRangeError, bearing_range, wrap_angle
from native.course.initialization import chain_odometry, initial_state
from native.course.linear_system import build_linear_system
from native.course.linearization import cost, linearize, whitened_residual
from native.solvers.gauss_newton import GaussNewtonConfig, gauss_newton, gradient_cosine
from native.solvers.registry import solve

EXACT_RTOL = 1e-12
"""Two vectorized computations of the same float expressions (order of operations may
differ: a few ulps on O(1..1e4) values)."""

FD_STEP = 1e-6
"""Central-difference step [m] for the residual's derivative (ranges here are >= 0.5 m)."""

FD_ATOL = 1e-5
"""Whitened Jacobian entries are <= ~1e3 here; central differences of step 1e-6 carry
~1e-13 / 1e-6 = 1e-7 rounding and ~1e-9 truncation error relative to them."""

STATE_ATOL = 1e-9
"""Two solves of the same well-conditioned least-squares problem [m]; on the course files,
the map's shape (the state with its mean offset removed)."""

GAUGE_ATOL = 1e-7
"""Rigid offset of the map on the course files [m]: the weak unit prior leaves it
conditioned by cond(A^T A) ~ 1e9, so two normal-equation solves differ there by ~1e-9
(measured 1.5e-9 on 2d_linear) while the shape agrees to 1e-12."""

WRAP_FACTOR = 100.0
"""The unwrapped residual's answer must be this many times further from the truth."""


def _covariance(rng: np.random.Generator, sigma_x: float, sigma_y: float) -> np.ndarray:
    """A non-diagonal SPD 2x2 covariance with the given standard deviations."""
    rho = rng.uniform(-0.6, 0.6)
    return np.array([[sigma_x**2, rho * sigma_x * sigma_y], [rho * sigma_x * sigma_y, sigma_y**2]])


def synthetic(
    seed: int,
    model: str,
    *,
    n_poses: int = 15,
    n_landmarks: int = 6,
    noise: bool = True,
) -> Dataset:
    """A small random dataset with correlated covariances; bearings stored unwrapped."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(0.0, 0.5, size=(n_poses - 1, 2)) + np.array([0.4, 0.0])
    traj = np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    lms = rng.uniform(traj.min(axis=0) - 3.0, traj.max(axis=0) + 3.0, size=(n_landmarks, 2))
    pairs = np.argwhere(rng.random((n_poses, n_landmarks)) < 0.5)
    extra = np.column_stack([rng.integers(0, n_poses, n_landmarks), np.arange(n_landmarks)])
    pairs = np.vstack([extra, pairs])  # every landmark observed at least once
    pairs = pairs[np.linalg.norm(lms[pairs[:, 1]] - traj[pairs[:, 0]], axis=1) > 0.5]
    assert np.unique(pairs[:, 1]).size == n_landmarks
    sigma_odom = _covariance(rng, 0.05, 0.08)
    r, l = traj[pairs[:, 0]], lms[pairs[:, 1]]  # noqa: E741
    if model == "linear":
        sigma_landmark = _covariance(rng, 0.1, 0.07)
        z = l - r
    else:
        sigma_landmark = _covariance(rng, 0.02, 0.1)  # (bearing [rad], range [m])
        z = bearing_range(r, l)
        z[:, 0] += 2 * np.pi * rng.integers(-1, 2, len(z))  # unwrapped, like the course's
    odom = np.diff(traj, axis=0)
    if noise:
        odom = odom + rng.multivariate_normal(np.zeros(2), sigma_odom, n_poses - 1)
        z = z + rng.multivariate_normal(np.zeros(2), sigma_landmark, len(z))
    arrays = {
        "gt_traj": traj,
        "gt_landmarks": lms,
        "odom": odom,
        "observations": np.column_stack([pairs, z]),
        "sigma_odom": sigma_odom,
        "sigma_landmark": sigma_landmark,
    }
    return from_arrays(arrays, model, name=f"synthetic_{model}_{seed}")


def _naive_system(dataset: Dataset, x: np.ndarray, prior_w: np.ndarray):
    """Course-style dense A, b: one measurement at a time (test oracle, small problems only)."""
    n_poses = dataset.n_poses
    w_odom = np.linalg.inv(scipy.linalg.sqrtm(dataset.sigma_odom).real)
    w_lm = np.linalg.inv(scipy.linalg.sqrtm(dataset.sigma_landmark).real)
    A = np.zeros((dataset.n_rows, dataset.n_cols))
    b = np.zeros(dataset.n_rows)
    A[0:2, 0:2] = prior_w
    b[0:2] = prior_w @ (-x[0:2])
    for t in range(n_poses - 1):
        rows = slice(2 + 2 * t, 4 + 2 * t)
        A[rows, 2 * t : 2 * t + 4] = w_odom @ np.hstack([-np.eye(2), np.eye(2)])
        b[rows] = w_odom @ (dataset.odom[t] - (x[2 * t + 2 : 2 * t + 4] - x[2 * t : 2 * t + 2]))
    for k in range(dataset.n_observations):
        i, j = int(dataset.pose_idx[k]), int(dataset.landmark_idx[k])
        pc, lc = 2 * i, 2 * n_poses + 2 * j
        dx, dy = x[lc] - x[pc], x[lc + 1] - x[pc + 1]
        z = dataset.measurements[k]
        if dataset.model == "linear":
            H = np.hstack([-np.eye(2), np.eye(2)])
            e = z - np.array([dx, dy])
        else:
            q = dx * dx + dy * dy
            d = math.sqrt(q)
            H = np.array([[dy / q, -dx / q, -dy / q, dx / q], [-dx / d, -dy / d, dx / d, dy / d]])
            e = np.array([math.remainder(z[0] - math.atan2(dy, dx), 2 * math.pi), z[1] - d])
        rows = slice(2 * n_poses + 2 * k, 2 * n_poses + 2 * k + 2)
        WH = w_lm @ H
        A[rows, pc : pc + 2] = WH[:, :2]
        A[rows, lc : lc + 2] = WH[:, 2:]
        b[rows] = w_lm @ e
    return A, b


def _perturbed_truth(dataset: Dataset, seed: int, scale: float = 0.1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return dataset.gt_state + rng.normal(0.0, scale, dataset.n_cols)


# ------------------------------------------------------------------------------------------
# Linearization
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("prior", ["unit", "odom"])
def test_linearize_linear_at_zero_equals_build_linear_system(prior: str) -> None:
    for seed in range(3):
        dataset = synthetic(seed, "linear")
        A, b = linearize(dataset, np.zeros(dataset.n_cols), prior=prior)
        A_lin, b_lin = build_linear_system(dataset, prior=prior)
        assert A.shape == A_lin.shape == (dataset.n_rows, dataset.n_cols)
        np.testing.assert_array_equal(A.toarray(), A_lin.toarray())
        np.testing.assert_array_equal(b, b_lin)


def test_linearize_linear_course_at_zero_equals_build_linear_system(
    linear_course_file: Path,
) -> None:
    dataset = load(linear_course_file)
    A, b = linearize(dataset, np.zeros(dataset.n_cols))
    A_lin, b_lin = build_linear_system(dataset)
    assert abs(A - A_lin).max() == 0.0
    np.testing.assert_array_equal(b, b_lin)


@pytest.mark.parametrize("model", ["linear", "bearing_range"])
@pytest.mark.parametrize("prior", ["unit", "odom"])
def test_linearize_matches_naive_loop(model: str, prior: str) -> None:
    for seed in range(3):
        dataset = synthetic(10 + seed, model)
        x = _perturbed_truth(dataset, seed)
        prior_w = (
            np.eye(2)
            if prior == "unit"
            else np.linalg.inv(scipy.linalg.sqrtm(dataset.sigma_odom).real)
        )
        A_naive, b_naive = _naive_system(dataset, x, prior_w)
        A, b = linearize(dataset, x, prior=prior)
        np.testing.assert_allclose(A.toarray(), A_naive, rtol=EXACT_RTOL, atol=1e-12)
        np.testing.assert_allclose(b, b_naive, rtol=EXACT_RTOL, atol=1e-12)
        assert cost(dataset, x, prior=prior) == pytest.approx(b_naive @ b_naive, rel=EXACT_RTOL)


@pytest.mark.parametrize("model", ["linear", "bearing_range"])
def test_linearize_jacobian_is_minus_residual_derivative(model: str) -> None:
    """``b(x) = W (z - h(x))``, so ``A = -db/dx``: checks every block's columns end to end."""
    dataset = synthetic(20, model)
    x = _perturbed_truth(dataset, 3)
    A, b = linearize(dataset, x)
    np.testing.assert_array_equal(b, whitened_residual(dataset, x))
    numeric = np.empty((dataset.n_rows, dataset.n_cols))
    for c in range(dataset.n_cols):
        e = np.zeros(dataset.n_cols)
        e[c] = FD_STEP
        numeric[:, c] = -(whitened_residual(dataset, x + e) - whitened_residual(dataset, x - e))
    numeric /= 2 * FD_STEP
    np.testing.assert_allclose(A.toarray(), numeric, rtol=0, atol=FD_ATOL)


def test_linearize_does_not_modify_state_and_checks_it() -> None:
    dataset = synthetic(1, "bearing_range")
    x = _perturbed_truth(dataset, 1)
    copy = x.copy()
    linearize(dataset, x)
    cost(dataset, x)
    np.testing.assert_array_equal(x, copy)
    with pytest.raises(ValueError, match="entries"):
        linearize(dataset, x[:-1])
    bad = x.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        cost(dataset, bad)


def test_linearize_zero_range_names_observation_pose_and_landmark() -> None:
    dataset = synthetic(2, "bearing_range")
    k = 4
    i, j = int(dataset.pose_idx[k]), int(dataset.landmark_idx[k])
    trajectory, landmarks = dataset.gt_traj.copy(), dataset.gt_landmarks.copy()
    landmarks[j] = trajectory[i]
    x = dataset.layout.join(trajectory, landmarks)
    first = int(np.flatnonzero((dataset.pose_idx == i) & (dataset.landmark_idx == j))[0])
    with pytest.raises(ZeroRangeError, match=rf"observation {first} \(pose {i}, landmark {j}\)"):
        linearize(dataset, x)


# ------------------------------------------------------------------------------------------
# Initialization
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["linear", "bearing_range"])
def test_initial_state_is_the_course_initialization(model: str) -> None:
    dataset = synthetic(30, model)
    x = initial_state(dataset)
    trajectory, landmarks = dataset.layout.split(x)
    expected_traj = np.zeros((dataset.n_poses, 2))
    for t in range(dataset.n_odometry):
        expected_traj[t + 1] = expected_traj[t] + dataset.odom[t]
    np.testing.assert_allclose(trajectory, expected_traj, rtol=EXACT_RTOL, atol=1e-12)
    np.testing.assert_allclose(chain_odometry(dataset.odom), expected_traj, rtol=EXACT_RTOL)
    expected_lm = np.full((dataset.n_landmarks, 2), np.nan)
    for k in range(dataset.n_observations):
        j = dataset.landmark_idx[k]
        if np.isnan(expected_lm[j, 0]):
            r = expected_traj[dataset.pose_idx[k]]
            m1, m2 = dataset.measurements[k]
            expected_lm[j] = r + (
                (m1, m2) if model == "linear" else (m2 * math.cos(m1), m2 * math.sin(m1))
            )
    np.testing.assert_allclose(landmarks, expected_lm, rtol=EXACT_RTOL, atol=1e-12)


def test_initial_state_noise_free_is_ground_truth() -> None:
    dataset = synthetic(31, "bearing_range", noise=False)
    np.testing.assert_allclose(initial_state(dataset), dataset.gt_state, rtol=0, atol=1e-12)


def test_initial_state_reports_unobserved_landmarks() -> None:
    dataset = synthetic(32, "bearing_range")
    # Bypass load-time validation (which rejects this) to check initialization is robust.
    widened = dataclasses.replace(
        dataset,
        gt_landmarks=np.vstack([dataset.gt_landmarks, [[50.0, 50.0], [60.0, 60.0]]]),
        landmark_ids=np.arange(dataset.n_landmarks + 2),
    )
    n = dataset.n_landmarks
    with pytest.raises(
        DatasetError, match=rf"2 landmark\(s\) never observed \(indices {n}, {n + 1}\)"
    ):
        initial_state(widened)


# ------------------------------------------------------------------------------------------
# Gauss-Newton
# ------------------------------------------------------------------------------------------


def _linear_solution(dataset: Dataset) -> np.ndarray:
    A, b = build_linear_system(dataset)
    return solve(A, b, "lu_colamd").x


def test_linear_dataset_converges_in_one_step() -> None:
    for seed in range(3):
        dataset = synthetic(40 + seed, "linear")
        result = gauss_newton(dataset, method="lu_colamd")
        assert result.converged, result.notes
        assert result.iterations == 1, result.trace
        assert len(result.trace) == 1
        assert result.trace[0].accepted
        np.testing.assert_allclose(result.state, _linear_solution(dataset), rtol=0, atol=STATE_ATOL)
        assert result.trace[0].cost_after == result.cost
        assert result.cost == pytest.approx(cost(dataset, _linear_solution(dataset)), rel=1e-12)
        assert "gradient" in result.notes[-1]


def test_linear_course_file_converges_in_one_step(linear_course_file: Path) -> None:
    dataset = load(linear_course_file)
    result = gauss_newton(dataset, method="lu_colamd")
    assert result.converged, result.notes
    assert result.iterations == 1, result.trace
    difference = (result.state - _linear_solution(dataset)).reshape(-1, 2)
    offset = difference.mean(axis=0)
    print(f"offset {offset} m, shape {np.abs(difference - offset).max():.3g} m")
    np.testing.assert_allclose(offset, 0.0, rtol=0, atol=GAUGE_ATOL)
    np.testing.assert_allclose(difference - offset, 0.0, rtol=0, atol=STATE_ATOL)


@pytest.mark.parametrize("seed", [50, 51, 52])
def test_bearing_range_synthetic_converges_monotonically(seed: int) -> None:
    dataset = synthetic(seed, "bearing_range")
    result = gauss_newton(dataset)
    assert result.converged, result.notes
    costs = [r.cost_before for r in result.trace] + [result.cost]
    assert all(b <= a for a, b in itertools.pairwise(costs)), costs
    assert result.method == "gn/lu_colamd"
    assert result.backend == "native"
    assert result.model == "bearing_range"
    # At the optimum the gradient of the cost vanishes.
    A, b = linearize(dataset, result.state)
    assert gradient_cosine(A, b) < 1e-7
    assert result.cost == pytest.approx(b @ b, rel=EXACT_RTOL)


def test_noise_free_bearing_range_recovers_ground_truth() -> None:
    """Zero residual: the cost falls by a large fraction each step; the step test ends it."""
    dataset = synthetic(53, "bearing_range", noise=False)
    start = _perturbed_truth(dataset, 4, scale=0.05)
    start[:2] = 0.0
    result = gauss_newton(dataset, initial=start)
    assert result.converged, result.notes
    np.testing.assert_allclose(result.state, dataset.gt_state, rtol=0, atol=1e-9)
    assert result.cost < 1e-12


def _unwrapped_gauss_newton(dataset: Dataset, x: np.ndarray, iterations: int) -> np.ndarray:
    """The bug being guarded against: GN with ``z_bearing - h_bearing`` left unwrapped."""
    w_lm = np.linalg.inv(scipy.linalg.sqrtm(dataset.sigma_landmark).real)
    first_obs_row = 2 * dataset.n_poses
    for _ in range(iterations):
        A, b = linearize(dataset, x)
        trajectory, landmarks = dataset.layout.split(x)
        h = bearing_range(trajectory[dataset.pose_idx], landmarks[dataset.landmark_idx])
        raw = dataset.measurements[:, 0] - h[:, 0]
        turns = np.column_stack([raw - wrap_angle(raw), np.zeros_like(raw)])
        b = b.copy()
        b[first_obs_row:] += (turns @ w_lm.T).ravel()
        x = x + solve(A, b, "lu_colamd").x
    return x


def test_wrapped_bearing_residual_gives_right_answer_where_unwrapped_does_not() -> None:
    """Landmarks behind the robot (bearings near +-pi), bearings stored below -pi."""
    rng = np.random.default_rng(60)
    n = 8
    traj = np.column_stack([np.linspace(0.0, 3.5, n), 0.05 * rng.standard_normal(n)])
    traj[0] = 0.0
    lms = np.array([[-4.0, 0.3], [-3.0, -0.4], [-5.0, 0.05], [2.0, 3.0]])
    pose, landmark = (g.ravel() for g in np.meshgrid(np.arange(n), np.arange(4), indexing="ij"))
    sigma_odom, sigma_landmark = np.diag([1e-4, 1e-4]), np.diag([1e-4, 1e-3])
    z = bearing_range(traj[pose], lms[landmark])
    z += rng.multivariate_normal(np.zeros(2), sigma_landmark, len(z))
    z[:, 0] = np.where(z[:, 0] > np.pi / 2, z[:, 0] - 2 * np.pi, z[:, 0])  # course-style storage
    assert np.sum(z[:, 0] < -np.pi) >= 10
    odom = np.diff(traj, axis=0) + rng.multivariate_normal(np.zeros(2), sigma_odom, n - 1)
    dataset = from_arrays(
        {
            "gt_traj": traj,
            "gt_landmarks": lms,
            "odom": odom,
            "observations": np.column_stack([pose, landmark, z]),
            "sigma_odom": sigma_odom,
            "sigma_landmark": sigma_landmark,
        },
        "bearing_range",
        name="behind",
    )
    # At the truth the wrapped whitened bearing residuals are noise-sized.
    b_truth = whitened_residual(dataset, dataset.gt_state)[2 * n :].reshape(-1, 2)
    assert np.abs(b_truth).max() < 5.0, np.abs(b_truth).max()

    wrapped = gauss_newton(dataset)
    assert wrapped.converged, wrapped.notes
    wrapped_error = np.abs(wrapped.state - dataset.gt_state).max()
    unwrapped = _unwrapped_gauss_newton(dataset, initial_state(dataset), 10)
    unwrapped_error = np.abs(unwrapped - dataset.gt_state).max()
    print(f"max error: wrapped {wrapped_error:.3g} m, unwrapped {unwrapped_error:.3g} m")
    assert wrapped_error < 0.1, wrapped_error
    assert unwrapped_error > WRAP_FACTOR * wrapped_error, (unwrapped_error, wrapped_error)


def _overshooting_problem() -> tuple[Dataset, np.ndarray]:
    """Two poses, one landmark; precise bearings, vague ranges, landmark started far off."""
    arrays = {
        "gt_traj": np.array([[0.0, 0.0], [1.0, 0.0]]),
        "gt_landmarks": np.array([[5.0, 0.0]]),
        "odom": np.array([[1.0, 0.0]]),
        "observations": np.array([[0, 0, 0.0, 5.0], [1, 0, 0.0, 4.0]]),
        "sigma_odom": 1e-4 * np.eye(2),
        "sigma_landmark": np.diag([1e-4, 1.0]),
    }
    dataset = from_arrays(arrays, "bearing_range", name="overshoot")
    start = dataset.layout.join(dataset.gt_traj, np.array([[-3.0, 4.0]]))
    return dataset, start


def test_cost_increase_is_reported_not_converged() -> None:
    dataset, start = _overshooting_problem()
    result = gauss_newton(dataset, initial=start)
    assert not result.converged
    rejected = [r for r in result.trace if not r.accepted]
    assert len(rejected) == 1
    assert rejected[0] is result.trace[-1]
    assert rejected[0].cost_after == rejected[0].cost_before  # the iterate was kept
    assert any("raised the cost" in note for note in result.notes), result.notes
    # The result is the last iterate before the increase, with its cost.
    assert result.cost == rejected[0].cost_before
    assert result.cost == pytest.approx(cost(dataset, result.state), rel=EXACT_RTOL)
    accepted_costs = [r.cost_after for r in result.trace if r.accepted]
    assert all(b < a for a, b in itertools.pairwise(accepted_costs))


def test_levenberg_marquardt_handles_the_cost_increase() -> None:
    dataset, start = _overshooting_problem()
    result = gauss_newton(dataset, initial=start, config=GaussNewtonConfig(lm=True))
    assert result.converged, result.notes
    assert result.method == "lm/lu_colamd"
    np.testing.assert_allclose(result.state, dataset.gt_state, rtol=0, atol=1e-9)
    rejected = [r for r in result.trace if not r.accepted]
    assert rejected, "this problem needs damping"
    kept = [r.cost_after for r in result.trace]
    assert all(b <= a for a, b in itertools.pairwise(kept)), kept  # LM never keeps an increase
    # Damping grows after each rejection and shrinks after each acceptance.
    config = GaussNewtonConfig()
    for prev, nxt in zip(result.trace, result.trace[1:], strict=False):
        factor = config.damping_factor
        expected = prev.damping * factor if not prev.accepted else prev.damping / factor
        expected = max(expected, config.min_damping)  # the floor
        assert nxt.damping == pytest.approx(expected, rel=1e-12)


def test_max_iterations_is_not_convergence() -> None:
    dataset = synthetic(54, "bearing_range")
    result = gauss_newton(dataset, config=GaussNewtonConfig(max_iterations=1))
    assert not result.converged
    assert result.iterations == 1
    assert "max_iterations=1" in result.notes[-1]


def test_initial_is_not_modified_and_result_is_independent() -> None:
    dataset = synthetic(55, "bearing_range")
    start = initial_state(dataset)
    copy = start.copy()
    result = gauss_newton(dataset, initial=start)
    np.testing.assert_array_equal(start, copy)
    assert not np.shares_memory(result.trajectory, start)
    with pytest.raises(ValueError, match="entries"):
        gauss_newton(dataset, initial=start[:-2])


def test_result_json_has_iterations_and_trace() -> None:
    result = gauss_newton(synthetic(56, "bearing_range"))
    out = result.to_json_dict()
    assert out["iterations"] == result.iterations == len(out["trace"])
    assert set(out["trace"][0]["timings"]) == {"linearize", "solve", "cost"}
    assert {"linearize", "solve", "factorize", "total"} <= set(out["timings"])


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("max_iterations", 0),
        ("cost_tolerance", -1.0),
        ("step_tolerance", float("nan")),
        ("damping_factor", 1.0),
        ("initial_damping", 0.0),
    ],
)
def test_config_rejects_bad_values(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        GaussNewtonConfig(**{field: value})
