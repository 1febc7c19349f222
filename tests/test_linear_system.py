"""The linear model: measurement functions, Jacobians and the whitened system."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import random_linear_arrays, random_linear_dataset

from native.course.linear_system import (
    assemble_whitened_system,
    build_linear_system,
    landmark_jacobian,
    landmark_measurement,
    odometry_jacobian,
    odometry_measurement,
    prior_sqrt_information,
)
from native.course.noise import sqrt_information
from native.schema.dataset import from_arrays, load

FD_STEP = 1e-6
"""Central-difference step [m]; the functions are linear, so only rounding (~1e-10) remains."""
FD_ATOL = 1e-8
"""Allowed difference between analytic and central-difference Jacobians."""
EXACT_RTOL = 1e-12
"""The vectorized build and the naive loop do the same float operations up to order."""


def central_difference(f, x: np.ndarray, step: float = FD_STEP) -> np.ndarray:
    """Jacobian of ``f: R^k -> R^d`` at ``x`` by central differences, shape (d, k)."""
    columns = []
    for i in range(x.size):
        dx = np.zeros_like(x)
        dx[i] = step
        columns.append((f(x + dx) - f(x - dx)) / (2 * step))
    return np.column_stack(columns)


@pytest.mark.parametrize(
    ("measurement", "jacobian"),
    [(odometry_measurement, odometry_jacobian), (landmark_measurement, landmark_jacobian)],
    ids=["odometry", "landmark"],
)
def test_jacobian_matches_central_differences(measurement, jacobian) -> None:
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = rng.normal(0.0, 10.0, size=4)
        numeric = central_difference(lambda v: measurement(v[:2], v[2:]), x)
        np.testing.assert_allclose(jacobian(), numeric, rtol=0, atol=FD_ATOL)


def test_measurements_are_vectorized() -> None:
    rng = np.random.default_rng(1)
    r, other = rng.normal(size=(7, 2)), rng.normal(size=(7, 2))
    np.testing.assert_allclose(odometry_measurement(r, other), other - r, rtol=0, atol=0)
    np.testing.assert_allclose(landmark_measurement(r, other), other - r, rtol=0, atol=0)
    assert odometry_measurement(r, other).shape == (7, 2)


def naive_linear_system(dataset, prior: str = "unit") -> tuple[np.ndarray, np.ndarray]:
    """A dense per-measurement loop, written independently of the library code."""
    n_p, n_l = dataset.n_poses, dataset.n_landmarks
    n_rows = 2 + 2 * (n_p - 1) + 2 * dataset.n_observations
    n_cols = 2 * (n_p + n_l)
    A = np.zeros((n_rows, n_cols))
    b = np.zeros(n_rows)
    w_odom = sqrt_information(dataset.sigma_odom)
    w_lm = sqrt_information(dataset.sigma_landmark)
    A[0:2, 0:2] = np.eye(2) if prior == "unit" else w_odom
    row = 2
    for t in range(n_p - 1):
        A[row : row + 2, 2 * t : 2 * t + 2] = -w_odom
        A[row : row + 2, 2 * t + 2 : 2 * t + 4] = w_odom
        b[row : row + 2] = w_odom @ dataset.odom[t]
        row += 2
    for k in range(dataset.n_observations):
        i, j = int(dataset.pose_idx[k]), int(dataset.landmark_idx[k])
        A[row : row + 2, 2 * i : 2 * i + 2] = -w_lm
        A[row : row + 2, 2 * n_p + 2 * j : 2 * n_p + 2 * j + 2] = w_lm
        b[row : row + 2] = w_lm @ dataset.measurements[k]
        row += 2
    return A, b


@pytest.mark.parametrize("full_covariance", [True, False], ids=["full_cov", "diagonal_cov"])
@pytest.mark.parametrize("prior", ["unit", "odom"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_build_equals_naive_loop(seed: int, prior: str, full_covariance: bool) -> None:
    rng = np.random.default_rng(seed)
    dataset = random_linear_dataset(
        rng, n_poses=7, n_landmarks=5, n_observations=20, full_covariance=full_covariance
    )
    A, b = build_linear_system(dataset, prior=prior)  # type: ignore[arg-type]
    A_ref, b_ref = naive_linear_system(dataset, prior)
    assert A.shape == (dataset.n_rows, dataset.n_cols) == A_ref.shape
    assert b.shape == (dataset.n_rows,)
    np.testing.assert_allclose(A.toarray(), A_ref, rtol=EXACT_RTOL, atol=0)
    np.testing.assert_allclose(b, b_ref, rtol=EXACT_RTOL, atol=1e-14)


def test_shape_and_prior_rows() -> None:
    dataset = random_linear_dataset(np.random.default_rng(3), n_poses=9, n_landmarks=4)
    A, b = build_linear_system(dataset)
    n_rows = 2 * (dataset.n_odometry + 1) + 2 * dataset.n_observations
    assert A.shape == (n_rows, 2 * (dataset.n_poses + dataset.n_landmarks))
    dense = A.toarray()
    np.testing.assert_allclose(dense[0:2, 0:2], np.eye(2), rtol=0, atol=0)
    np.testing.assert_allclose(dense[0:2, 2:], 0.0, rtol=0, atol=0)
    np.testing.assert_allclose(b[0:2], 0.0, rtol=0, atol=0)
    A_odom, _ = build_linear_system(dataset, prior="odom")
    np.testing.assert_allclose(
        A_odom.toarray()[0:2, 0:2], prior_sqrt_information(dataset, "odom"), rtol=0, atol=0
    )


def test_exact_zeros_are_not_stored() -> None:
    dataset = random_linear_dataset(np.random.default_rng(4), full_covariance=False)
    A, _ = build_linear_system(dataset)
    # Diagonal covariances: each measurement row touches one coordinate of each of 2 variables.
    assert A.nnz == 2 + 4 * dataset.n_odometry + 4 * dataset.n_observations
    assert np.all(A.data != 0.0)


def test_least_squares_solution_recovers_noise_free_truth() -> None:
    """Without noise, the system is consistent and x = ground truth (pose 0 at the origin)."""
    rng = np.random.default_rng(5)
    arrays = random_linear_arrays(rng, n_poses=8, n_landmarks=5, n_observations=25)
    gt_traj = arrays["gt_traj"] - arrays["gt_traj"][0]
    gt_landmarks = arrays["gt_landmarks"] - arrays["gt_traj"][0]
    obs = arrays["observations"].copy()
    pose_idx, landmark_idx = obs[:, 0].astype(int), obs[:, 1].astype(int)
    obs[:, 2:] = gt_landmarks[landmark_idx] - gt_traj[pose_idx]
    exact = dict(arrays, gt_traj=gt_traj, gt_landmarks=gt_landmarks, observations=obs)
    exact["odom"] = np.diff(gt_traj, axis=0)
    dataset = from_arrays(exact, "linear", name="exact_linear")
    A, b = build_linear_system(dataset)
    x = np.linalg.lstsq(A.toarray(), b, rcond=None)[0]
    np.testing.assert_allclose(x, dataset.gt_state, rtol=0, atol=1e-9)
    np.testing.assert_allclose(A @ dataset.gt_state, b, rtol=0, atol=1e-9)


def test_inputs_are_not_mutated() -> None:
    dataset = random_linear_dataset(np.random.default_rng(6))
    before = {k: v.copy() for k, v in dataset.to_npz_dict().items()}
    build_linear_system(dataset)
    for key, value in dataset.to_npz_dict().items():
        np.testing.assert_array_equal(value, before[key], err_msg=key)


def test_assemble_places_blocks_model_agnostically() -> None:
    """Arbitrary blocks land in (pose t | pose t+1) and (pose | landmark) columns."""
    rng = np.random.default_rng(7)
    dataset = random_linear_dataset(rng, n_poses=4, n_landmarks=3, n_observations=5)
    layout = dataset.layout
    prior_p = rng.normal(size=(2, 2))
    prior_r = rng.normal(size=2)
    odom_j = rng.normal(size=(3, 2, 4))
    odom_r = rng.normal(size=(3, 2))
    obs_j = rng.normal(size=(5, 2, 4))
    obs_r = rng.normal(size=(5, 2))
    A, b = assemble_whitened_system(
        layout,
        prior_p,
        prior_r,
        odom_j,
        odom_r,
        dataset.pose_idx,
        dataset.landmark_idx,
        obs_j,
        obs_r,
    )
    dense = A.toarray()
    np.testing.assert_allclose(dense[0:2, layout.pose_slice(0)], prior_p, rtol=0, atol=0)
    for t in range(3):
        rows = slice(2 + 2 * t, 4 + 2 * t)
        np.testing.assert_allclose(dense[rows, layout.pose_slice(t)], odom_j[t, :, :2], atol=0)
        np.testing.assert_allclose(dense[rows, layout.pose_slice(t + 1)], odom_j[t, :, 2:], atol=0)
    for k in range(5):
        rows = slice(8 + 2 * k, 10 + 2 * k)
        i, j = int(dataset.pose_idx[k]), int(dataset.landmark_idx[k])
        np.testing.assert_allclose(dense[rows, layout.pose_slice(i)], obs_j[k, :, :2], atol=0)
        np.testing.assert_allclose(dense[rows, layout.landmark_slice(j)], obs_j[k, :, 2:], atol=0)
    np.testing.assert_allclose(b, np.concatenate([prior_r, odom_r.ravel(), obs_r.ravel()]), atol=0)
    assert A.nnz == np.count_nonzero(dense)


def test_bearing_range_dataset_is_refused() -> None:
    arrays = random_linear_arrays(np.random.default_rng(8))
    arrays["observations"][:, 3] = np.abs(arrays["observations"][:, 3]) + 0.5  # positive ranges
    dataset = from_arrays(arrays, "bearing_range", name="random_bearing_range")
    with pytest.raises(ValueError, match="Gauss-Newton"):
        build_linear_system(dataset)


def test_course_file_system_shape(linear_course_file) -> None:

    dataset = load(linear_course_file)
    A, b = build_linear_system(dataset)
    assert A.shape == (2 * dataset.n_poses + 2 * dataset.n_observations, dataset.n_cols)
    assert b.shape == (A.shape[0],)
    # Isotropic course covariances: 2 non-zeros per odometry/observation row, 1 per prior row.
    assert A.nnz == 2 + 4 * dataset.n_odometry + 4 * dataset.n_observations
