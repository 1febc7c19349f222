"""The faulty linearization: native's whitened blocks with one fault injected.

Built from native's public building blocks (`native.course.linear_system`,
`native.course.bearing_range`, `native.course.noise`); with no fault it reproduces
`native.course.linearization.linearize` exactly (tested).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse

from native.course.bearing_range import (
    bearing_range,
    bearing_range_D_pose_landmark,
    bearing_range_residual,
)
from native.course.linear_system import (
    PriorWeight,
    assemble_whitened_system,
    landmark_jacobian,
    landmark_measurement,
    odometry_jacobian,
    odometry_measurement,
    prior_sqrt_information,
)
from native.course.noise import sqrt_information, whiten
from native.schema.dataset import Dataset

from .catalogue import Fault


def _sqrt_information(fault: Fault | None, sigma: np.ndarray) -> np.ndarray:
    """The whitening matrix the (faulty) code uses for covariance ``sigma``."""
    name = None if fault is None else fault.name
    if name == "sigma_inverse":
        return np.linalg.inv(sigma)
    if name == "correlation_ignored":
        return np.diag(1.0 / np.sqrt(np.diag(sigma)))
    return sqrt_information(sigma)


def _observations(
    fault: Fault | None, dataset: Dataset, robot: np.ndarray, landmark: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unwhitened observation residuals (n_obs, 2) and Jacobians (n_obs, 2, 4)."""
    name = None if fault is None else fault.name
    z = dataset.measurements
    if dataset.model == "linear":
        residual = z - landmark_measurement(robot, landmark)
        jac = np.broadcast_to(landmark_jacobian(), (dataset.n_observations, 2, 4)).copy()
    else:
        predicted = bearing_range(robot, landmark)
        jac = bearing_range_D_pose_landmark(robot, landmark)
        if name == "bearing_range_swapped":
            predicted, jac = predicted[:, ::-1], jac[:, ::-1, :]
        if name == "bearing_unwrapped":
            residual = z - predicted
        else:
            residual = bearing_range_residual(z, predicted)
    if name == "jacobian_sign":
        jac[:, 0, 0] = -jac[:, 0, 0]
    return residual, jac


def _whitened_parts(
    fault: Fault | None, dataset: Dataset, x: np.ndarray, prior: PriorWeight
) -> dict[str, np.ndarray]:
    """Every whitened block of the (faulty) linearization at ``x``, by name."""
    name = None if fault is None else fault.name
    trajectory, landmarks = dataset.layout.split(x)
    w_prior = prior_sqrt_information(dataset, prior)
    if name == "missing_prior":
        w_prior = np.zeros((2, 2))
    w_odom = _sqrt_information(fault, dataset.sigma_odom)
    w_lm = _sqrt_information(fault, dataset.sigma_landmark)
    r_t, r_next = trajectory[:-1], trajectory[1:]
    if name == "odometry_reversed":
        odom_predicted, odom_jac = odometry_measurement(r_next, r_t), -odometry_jacobian()
    else:
        odom_predicted, odom_jac = odometry_measurement(r_t, r_next), odometry_jacobian()
    landmark_idx = dataset.landmark_idx
    if name == "landmark_off_by_one":
        landmark_idx = (landmark_idx - 1) % dataset.n_landmarks  # numpy's wrap of index -1
    residual, jac = _observations(
        fault, dataset, trajectory[dataset.pose_idx], landmarks[landmark_idx]
    )
    return {
        "prior_sqrt_info": w_prior,
        "prior_residual": w_prior @ (-trajectory[0]),
        "odom_jacobians": np.broadcast_to(w_odom @ odom_jac, (dataset.n_odometry, 2, 4)),
        "odom_residuals": whiten(w_odom, dataset.odom - odom_predicted),
        "obs_landmark_idx": landmark_idx,
        "obs_jacobians": whiten(w_lm, jac),
        "obs_residuals": whiten(w_lm, residual),
    }


def faulty_linearize(
    fault: Fault | None, dataset: Dataset, x: np.ndarray, *, prior: PriorWeight = "unit"
) -> tuple[scipy.sparse.csr_array, np.ndarray]:
    """`native.course.linearization.linearize` with ``fault`` injected (None: no fault).

    Parameters
    ----------
    fault : Fault or None
        The fault; None reproduces native's linearization exactly (tested).
    dataset : Dataset
    x : ndarray, shape (n_cols,)
        Linearization point [m]. Not modified.
    prior : {'unit', 'odom'}

    Returns
    -------
    A : scipy.sparse.csr_array, shape (M, N)
    b : ndarray, shape (M,)
        Same rows and order as native's; only the faulty blocks differ.
    """
    parts = _whitened_parts(fault, dataset, np.asarray(x, dtype=float), prior)
    A, b = assemble_whitened_system(
        dataset.layout,
        parts["prior_sqrt_info"],
        parts["prior_residual"],
        parts["odom_jacobians"],
        parts["odom_residuals"],
        dataset.pose_idx,
        parts["obs_landmark_idx"],
        parts["obs_jacobians"],
        parts["obs_residuals"],
    )
    assert A.shape == (dataset.n_rows, dataset.n_cols)
    return A, b


def faulty_cost(
    fault: Fault | None, dataset: Dataset, x: np.ndarray, *, prior: PriorWeight = "unit"
) -> float:
    """The cost ``||b(x)||²`` the faulty code computes at ``x`` (no ``A`` built)."""
    parts = _whitened_parts(fault, dataset, np.asarray(x, dtype=float), prior)
    squares = [np.sum(parts[k] ** 2) for k in ("prior_residual", "odom_residuals", "obs_residuals")]
    return float(sum(squares))
