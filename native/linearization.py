"""Linearization of either measurement model at a state ``x``: the Gauss-Newton system.

Same rows, order and whitening as `native.linear_system.build_linear_system`::

    rows 0:2                  prior on pose 0     A = P,             b = P (0 - r_0)
    rows 2 + 2t : 4 + 2t      odometry t          A = W_o [-I  I],   b = W_o (z_t - (r_{t+1} - r_t))
    rows 2 n_poses + 2k : +2  observation k       A = W_l H_k(x),    b = W_l e_k

where ``H_k`` is the model's Jacobian w.r.t. (pose | landmark) at ``x`` and ``e_k = z_k - h(x)``
with the bearing component wrapped to ``[-pi, pi)`` (`native.bearing_range.bearing_range_residual`).
The Gauss-Newton step is the least-squares solution ``dx`` of ``A dx ~= b``; ``x + dx`` is the
next iterate. The cost (project convention)::

    cost(x) = || b(x) ||^2 = sum_i || Sigma_i^{-1/2} (z_i - h_i(x)) ||^2

For the linear model at ``x = 0`` this is exactly `build_linear_system`.

Reference: CMU 16-833 "Linear and Nonlinear SLAM Solvers", section 2 (``create_linear_system``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse

from .bearing_range import (
    ZeroRangeError,
    bearing_range,
    bearing_range_D_pose_landmark,
    bearing_range_residual,
)
from .dataset import Dataset
from .linear_system import (
    PriorWeight,
    assemble_whitened_system,
    landmark_jacobian,
    landmark_measurement,
    odometry_jacobian,
    odometry_measurement,
    prior_sqrt_information,
)
from .noise import sqrt_information, whiten


def _check_state(dataset: Dataset, x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=float).reshape(-1)
    if x.shape != (dataset.n_cols,):
        raise ValueError(f"state has {x.size} entries, {dataset.name} needs {dataset.n_cols}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"state has {int(np.sum(~np.isfinite(x)))} non-finite entries")
    return x


def _observation_blocks(
    dataset: Dataset, robot: np.ndarray, landmark: np.ndarray, *, jacobians: bool
) -> tuple[np.ndarray, np.ndarray | None]:
    """Unwhitened observation residuals (n_obs, 2) and, if asked, Jacobians (n_obs, 2, 4)."""
    if dataset.model == "linear":
        residual = dataset.measurements - landmark_measurement(robot, landmark)
        linear_jac = np.broadcast_to(landmark_jacobian(), (dataset.n_observations, 2, 4))
        return residual, (linear_jac if jacobians else None)
    try:
        residual = bearing_range_residual(dataset.measurements, bearing_range(robot, landmark))
        jac = bearing_range_D_pose_landmark(robot, landmark) if jacobians else None
    except ZeroRangeError as exc:
        k = exc.row
        raise ZeroRangeError(
            f"{dataset.name}: observation {k} (pose {int(dataset.pose_idx[k])}, landmark "
            f"{int(dataset.landmark_idx[k])}): landmark estimate coincides with the robot "
            f"({exc.distance:.3g} m apart); bearing undefined",
            k,
            exc.distance,
        ) from None
    return residual, jac


def _residual_parts(
    dataset: Dataset, x: np.ndarray, prior: PriorWeight, *, jacobians: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
    """Whitened (prior, odometry, observation) residuals, observation Jacobians, W_o, W_l."""
    trajectory, landmarks = dataset.layout.split(x)
    w_prior = prior_sqrt_information(dataset, prior)
    w_odom = sqrt_information(dataset.sigma_odom)
    w_lm = sqrt_information(dataset.sigma_landmark)
    prior_residual = w_prior @ (-trajectory[0])
    odom_residual = whiten(
        w_odom, dataset.odom - odometry_measurement(trajectory[:-1], trajectory[1:])
    )
    robot = trajectory[dataset.pose_idx]
    landmark = landmarks[dataset.landmark_idx]
    obs_residual, obs_jac = _observation_blocks(dataset, robot, landmark, jacobians=jacobians)
    return prior_residual, odom_residual, whiten(w_lm, obs_residual), obs_jac, w_odom, w_lm


def linearize(
    dataset: Dataset, x: np.ndarray, *, prior: PriorWeight = "unit"
) -> tuple[scipy.sparse.csr_array, np.ndarray]:
    """Whitened Gauss-Newton system ``A dx ~= b`` at state ``x``, vectorized.

    Parameters
    ----------
    dataset : Dataset
        Linear or bearing-range.
    x : ndarray, shape (n_cols,)
        Linearization point, `native.dataset.StateLayout` order [m]. Not modified.
    prior : {'unit', 'odom'}
        Weight of the prior on pose 0 (`native.linear_system.PriorWeight`).

    Returns
    -------
    A : scipy.sparse.csr_array, shape (M, N)
        Whitened Jacobian, rows in the course order (see the module docstring).
    b : ndarray, shape (M,)
        Whitened residual ``Sigma^{-1/2} (z - h(x))``, bearings wrapped [dimensionless].

    Raises
    ------
    ValueError
        If ``x`` has the wrong size or non-finite entries.
    native.bearing_range.ZeroRangeError
        A `ValueError`: a bearing-range observation has its landmark estimate on top of its
        robot (observation, pose and landmark named in the message).
    """
    x = _check_state(dataset, x)
    prior_res, odom_res, obs_res, obs_jac, w_odom, w_lm = _residual_parts(
        dataset, x, prior, jacobians=True
    )
    assert obs_jac is not None
    n_odom = dataset.n_odometry
    odom_jac = np.broadcast_to(w_odom @ odometry_jacobian(), (n_odom, 2, 4))
    A, b = assemble_whitened_system(
        dataset.layout,
        prior_sqrt_information(dataset, prior),
        prior_res,
        odom_jac,
        odom_res,
        dataset.pose_idx,
        dataset.landmark_idx,
        whiten(w_lm, obs_jac),
        obs_res,
    )
    assert A.shape == (dataset.n_rows, dataset.n_cols)
    assert b.shape == (dataset.n_rows,)
    return A, b


def whitened_residual(
    dataset: Dataset, x: np.ndarray, *, prior: PriorWeight = "unit"
) -> np.ndarray:
    """``b(x)`` of `linearize` without building ``A``.

    Returns
    -------
    ndarray, shape (M,)
        Whitened residuals in the course row order [dimensionless].
    """
    x = _check_state(dataset, x)
    prior_res, odom_res, obs_res, _, _, _ = _residual_parts(dataset, x, prior, jacobians=False)
    return np.concatenate([prior_res, odom_res.reshape(-1), obs_res.reshape(-1)])


def cost(dataset: Dataset, x: np.ndarray, *, prior: PriorWeight = "unit") -> float:
    """Project cost ``sum_i ||whitened residual_i||^2`` at ``x`` (twice GTSAM's error).

    Parameters
    ----------
    dataset : Dataset
    x : ndarray, shape (n_cols,)
        State [m].
    prior : {'unit', 'odom'}
        Weight of the prior on pose 0.

    Returns
    -------
    float
        Dimensionless.
    """
    r = whitened_residual(dataset, x, prior=prior)
    return float(r @ r)
