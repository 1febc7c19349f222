"""Linearization of either measurement model at a state ``x``: the Gauss-Newton system.

Same rows, order and whitening as `native.course.linear_system.build_linear_system`::

    rows 0:2                  prior on pose 0     A = P,             b = P (0 - r_0)
    rows 2 + 2t : 4 + 2t      odometry t          A = W_o [-I  I],   b = W_o (z_t - (r_{t+1} - r_t))
    rows 2 n_poses + 2k : +2  observation k       A = W_l H_k(x),    b = W_l e_k

where ``H_k`` is the model's Jacobian w.r.t. (pose | landmark) at ``x`` and ``e_k = z_k - h(x)``
with the bearing component wrapped to ``[-pi, pi)``
(`native.course.bearing_range.bearing_range_residual`). The Gauss-Newton step is the least-squares
solution ``dx`` of ``A dx ~= b``; ``x + dx`` is the next iterate. The cost (project convention)::

    cost(x) = || b(x) ||^2 = sum_i || Sigma_i^{-1/2} (z_i - h_i(x)) ||^2

For the linear model at ``x = 0`` this is exactly `build_linear_system`.

Reference: CMU 16-833 "Linear and Nonlinear SLAM Solvers", section 2 (``create_linear_system``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse

from ..schema.dataset import Dataset, StateLayout
from .bearing_range import (
    ZeroRangeError,
    bearing_range,
    bearing_range_residual,
    bearing_range_with_jacobian,
)
from .linear_system import (
    PriorWeight,
    Whitening,
    assemble_whitened_system,
    landmark_jacobian,
    landmark_measurement,
    odometry_measurement,
    whitening,
)
from .noise import whiten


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
        if jacobians:
            predicted, jac = bearing_range_with_jacobian(robot, landmark)
        else:
            predicted, jac = bearing_range(robot, landmark), None
        residual = bearing_range_residual(dataset.measurements, predicted)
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


@dataclass(frozen=True, eq=False)
class WhitenedBlocks:
    """One linearization as whitened per-measurement blocks, before any scatter into ``A``.

    Row ``k`` of each kind is the measurement of that kind in the course order; ``b`` is
    their residuals concatenated in the row order of `linearize`.
    """

    layout: StateLayout
    """Column order of the state."""
    pose_idx: np.ndarray
    """Pose of each observation, shape (n_obs,)."""
    landmark_idx: np.ndarray
    """Landmark of each observation, shape (n_obs,)."""
    prior_jacobian: np.ndarray
    """Whitened Jacobian ``P`` (2, 2) of the prior on pose 0."""
    odom_jacobian: np.ndarray
    """Whitened ``W_o [-I I]`` (2, 4), the same for every odometry measurement."""
    obs_whitening: np.ndarray
    """Whitening matrix ``W_l`` (2, 2) of every observation."""
    obs_model_jacobians: np.ndarray | None
    """Unwhitened observation blocks ``H_k`` (n_obs, 2, 4) on (pose | landmark), as the
    model returns them; None when only the residual was asked for."""
    obs_landmark_jacobians: np.ndarray | None
    """Bearing-range only (else None): the whitened landmark halves ``L_k = W_l H_k[:, 2:]``
    entry-major, shape (2, 2, n_obs) (``[r, a, k]``, each ``(r, a)`` contiguous). The pose
    half is ``-L_k``, so ``J_k^T J_k = [[M, -M], [-M, M]]`` with ``M = L_k^T L_k``: what
    `native.course.structure.SystemStructure.normal_equations` scatters."""
    b: np.ndarray
    """Whitened residuals ``(M,)``: prior (2), odometry (2 n_odom), observations (2 n_obs)."""

    @functools.cached_property
    def obs_jacobians(self) -> np.ndarray | None:
        """Whitened observation blocks ``W_l H_k`` (n_obs, 2, 4) on (pose | landmark); None
        when only the residual was asked for. Formed on first use (the QR path's ``A``)."""
        H = self.obs_model_jacobians
        if H is None:
            return None
        if H.strides[0] == 0:  # the linear model: one constant block, whitened once
            return np.broadcast_to(self.obs_whitening @ H[0], H.shape)
        return whiten(self.obs_whitening, H)

    @property
    def prior_residual(self) -> np.ndarray:
        """Whitened prior residual, shape (2,)."""
        return self.b[:2]

    @property
    def odom_residuals(self) -> np.ndarray:
        """Whitened odometry residuals, shape (n_odom, 2) (a view of `b`)."""
        return self.b[2 : 2 * self.layout.n_poses].reshape(-1, 2)

    @property
    def obs_residuals(self) -> np.ndarray:
        """Whitened observation residuals, shape (n_obs, 2) (a view of `b`)."""
        return self.b[2 * self.layout.n_poses :].reshape(-1, 2)

    @property
    def cost(self) -> float:
        """``||b||^2``, the project cost at the linearization point."""
        return float(self.b @ self.b)

    def system(self) -> tuple[scipy.sparse.csr_array, np.ndarray]:
        """The sparse ``A (M, N)`` and ``b (M,)`` (`assemble_whitened_system`)."""
        if self.obs_jacobians is None:
            raise ValueError("these blocks hold residuals only (linearized with jacobians=False)")
        n_odom = self.layout.n_poses - 1
        return assemble_whitened_system(
            self.layout,
            self.prior_jacobian,
            self.prior_residual,
            np.broadcast_to(self.odom_jacobian, (n_odom, 2, 4)),
            self.odom_residuals,
            self.pose_idx,
            self.landmark_idx,
            self.obs_jacobians,
            self.obs_residuals,
        )


def linearize_blocks(
    dataset: Dataset, x: np.ndarray, weights: Whitening, *, jacobians: bool = True
) -> WhitenedBlocks:
    """Whitened residuals (and Jacobian blocks) of every measurement at ``x``.

    Parameters
    ----------
    dataset : Dataset
    x : ndarray, shape (n_cols,)
        Linearization point [m]; checked for size and finiteness. Not modified.
    weights : Whitening
        The dataset's whitening matrices (`native.course.linear_system.whitening`), computed once
        per dataset by callers that linearize repeatedly.
    jacobians : bool
        Also compute the observation Jacobians (False: residuals only, for the cost).

    Returns
    -------
    WhitenedBlocks

    Raises
    ------
    ValueError, native.course.bearing_range.ZeroRangeError
        As `linearize`.
    """
    x = _check_state(dataset, x)
    layout = dataset.layout
    off = layout.landmark_offset
    trajectory, landmarks = x[:off].reshape(-1, 2), x[off:].reshape(-1, 2)
    robot = np.take(trajectory, dataset.pose_idx, axis=0)
    landmark = np.take(landmarks, dataset.landmark_idx, axis=0)
    obs_res, obs_jac = _observation_blocks(dataset, robot, landmark, jacobians=jacobians)
    b = np.empty(dataset.n_rows)
    np.matmul(weights.prior, -trajectory[0], out=b[:2])
    n = 2 * layout.n_poses
    odom_res = dataset.odom - odometry_measurement(trajectory[:-1], trajectory[1:])
    np.matmul(odom_res, weights.odometry.T, out=b[2:n].reshape(-1, 2))
    np.matmul(obs_res, weights.landmark.T, out=b[n:].reshape(-1, 2))
    landmark_half = None
    if obs_jac is not None and dataset.model != "linear":
        # H (n, 2, 4) is a view of an entry-major (2, 4, n) array: its landmark half is
        # [:, 2:], whitened in one (2, 2) @ (2, 2 n) product.
        D = np.ascontiguousarray(obs_jac.transpose(1, 2, 0)[:, 2:])
        landmark_half = (weights.landmark @ D.reshape(2, -1)).reshape(D.shape)
    return WhitenedBlocks(
        layout=layout,
        pose_idx=dataset.pose_idx,
        landmark_idx=dataset.landmark_idx,
        prior_jacobian=weights.prior,
        odom_jacobian=weights.odometry_block,
        obs_whitening=weights.landmark,
        obs_model_jacobians=obs_jac,
        obs_landmark_jacobians=landmark_half,
        b=b,
    )


def linearize(
    dataset: Dataset, x: np.ndarray, *, prior: PriorWeight = "unit"
) -> tuple[scipy.sparse.csr_array, np.ndarray]:
    """Whitened Gauss-Newton system ``A dx ~= b`` at state ``x``, vectorized.

    Parameters
    ----------
    dataset : Dataset
        Linear or bearing-range.
    x : ndarray, shape (n_cols,)
        Linearization point, `native.schema.dataset.StateLayout` order [m]. Not modified.
    prior : {'unit', 'odom'}
        Weight of the prior on pose 0 (`native.course.linear_system.PriorWeight`).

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
    native.course.bearing_range.ZeroRangeError
        A `ValueError`: a bearing-range observation has its landmark estimate on top of its
        robot (observation, pose and landmark named in the message).
    """
    A, b = linearize_blocks(dataset, x, whitening(dataset, prior)).system()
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
    return linearize_blocks(dataset, x, whitening(dataset, prior), jacobians=False).b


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
