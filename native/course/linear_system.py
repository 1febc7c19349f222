"""The linear SLAM model and its whitened sparse least-squares system ``A x ~= b``.

Measurement functions (global frame, robot position only)::

    odometry   h_o(r_t, r_{t+1}) = r_{t+1} - r_t        H_o = [-I  I]  w.r.t. (r_t, r_{t+1})
    landmark   h_l(r, l)         = l - r                H_l = [-I  I]  w.r.t. (r, l)

Each measurement ``z_i`` with covariance ``Sigma_i`` contributes two whitened rows::

    A_i = Sigma_i^{-1/2} H_i,      b_i = Sigma_i^{-1/2} (z_i - h_i(x0))

with the symmetric square root `native.course.noise.sqrt_information` (the course's choice). For the
linear model ``x0 = 0`` and ``h_i(0) = 0``, so ``b_i = Sigma_i^{-1/2} z_i`` and the least-squares
solution of ``A x ~= b`` is the estimate itself.

Row order (the course's)::

    rows 0:2                      prior on pose 0        A = P (2x2), b = P (0 - r_0(x0))
    rows 2 + 2t : 4 + 2t          odometry t = 0 .. n_poses - 2
    rows 2 n_poses + 2k : +2      observation k in file order

so ``M = 2 (n_odom + 1) + 2 n_obs`` and ``N = 2 (n_poses + n_landmarks)``.

Reference: CMU 16-833 "Linear and Nonlinear SLAM Solvers", section 1 (linear SLAM).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse

from ..schema.dataset import Dataset, StateLayout
from .noise import sqrt_information, whiten

PriorWeight = Literal["unit", "odom"]
"""Weight of the prior on pose 0: ``unit`` is the identity (course starter code); ``odom``
whitens it with ``Sigma_odom^{-1/2}`` (course errata). The estimate is the same either way
(the prior residual is zero at the optimum); marginal covariances are not."""


def odometry_measurement(r_t: np.ndarray, r_next: np.ndarray) -> np.ndarray:
    """Predicted odometry ``h_o = r_next - r_t`` in the global frame.

    Parameters
    ----------
    r_t, r_next : ndarray, shape (n, 2) or (2,)
        Robot positions at times t and t+1 [m].

    Returns
    -------
    ndarray, shape (n, 2) or (2,)
        Displacement [m].
    """
    return np.asarray(r_next, dtype=float) - np.asarray(r_t, dtype=float)


def odometry_jacobian() -> np.ndarray:
    """``odometry_D_poses``: Jacobian of `odometry_measurement` w.r.t. ``(r_t, r_next)``.

    Returns
    -------
    ndarray, shape (2, 4)
        ``[-I, I]``; constant (the model is linear).
    """
    return np.hstack([-np.eye(2), np.eye(2)])


def landmark_measurement(r: np.ndarray, l: np.ndarray) -> np.ndarray:  # noqa: E741
    """Predicted linear landmark measurement ``h_l = l - r`` in the global frame.

    Parameters
    ----------
    r : ndarray, shape (n, 2) or (2,)
        Robot positions [m].
    l : ndarray, shape (n, 2) or (2,)
        Landmark positions [m].

    Returns
    -------
    ndarray, shape (n, 2) or (2,)
        Landmark relative to robot [m].
    """
    return np.asarray(l, dtype=float) - np.asarray(r, dtype=float)


def landmark_jacobian() -> np.ndarray:
    """``landmark_D_pose_landmark``: Jacobian of `landmark_measurement` w.r.t. ``(r, l)``.

    Returns
    -------
    ndarray, shape (2, 4)
        ``[-I, I]``; constant.
    """
    return np.hstack([-np.eye(2), np.eye(2)])


def prior_sqrt_information(dataset: Dataset, prior: PriorWeight = "unit") -> np.ndarray:
    """Whitening matrix of the prior on pose 0.

    Parameters
    ----------
    dataset : Dataset
        Supplies ``sigma_odom`` for ``prior='odom'``.
    prior : {'unit', 'odom'}
        ``unit``: identity (course starter); ``odom``: ``Sigma_odom^{-1/2}`` (course errata).

    Returns
    -------
    ndarray, shape (2, 2)
    """
    if prior == "unit":
        return np.eye(2)
    if prior == "odom":
        return sqrt_information(dataset.sigma_odom)
    raise ValueError(f"unknown prior weight {prior!r}; choose 'unit' or 'odom'")


@dataclass(frozen=True)
class Whitening:
    """The three whitening matrices of a dataset, computed (and validated) once."""

    prior: np.ndarray
    """``P`` (2, 2) of the prior on pose 0 (`prior_sqrt_information`)."""
    odometry: np.ndarray
    """``W_o = Sigma_odom^{-1/2}`` (2, 2)."""
    landmark: np.ndarray
    """``W_l = Sigma_landmark^{-1/2}`` (2, 2)."""

    @functools.cached_property
    def odometry_block(self) -> np.ndarray:
        """Whitened odometry Jacobian ``W_o [-I I]`` (2, 4), the same for every step."""
        return self.odometry @ odometry_jacobian()


def whitening(dataset: Dataset, prior: PriorWeight = "unit") -> Whitening:
    """`Whitening` of ``dataset``: one `sqrt_information` per covariance.

    Parameters
    ----------
    dataset : Dataset
    prior : {'unit', 'odom'}
        Weight of the prior on pose 0 (see `PriorWeight`).

    Returns
    -------
    Whitening
    """
    w_odom = sqrt_information(dataset.sigma_odom)
    w_prior = w_odom if prior == "odom" else prior_sqrt_information(dataset, prior)
    return Whitening(w_prior, w_odom, sqrt_information(dataset.sigma_landmark))


def assemble_whitened_system(
    layout: StateLayout,
    prior_sqrt_info: np.ndarray,
    prior_residual: np.ndarray,
    odom_jacobians: np.ndarray,
    odom_residuals: np.ndarray,
    obs_pose_idx: np.ndarray,
    obs_landmark_idx: np.ndarray,
    obs_jacobians: np.ndarray,
    obs_residuals: np.ndarray,
) -> tuple[scipy.sparse.csr_array, np.ndarray]:
    """Scatter already-whitened blocks into the sparse system ``A (M, N)``, ``b (M,)``.

    Model-agnostic: the linear model and the linearized bearing-range model both call it.
    One set of triplets, already in CSR order, so CSR is built from them directly (the
    same matrix as a COO build converted to CSR). Entries that are zero in every block of a
    kind (prior, odometry, observations) are not stored.

    Parameters
    ----------
    layout : StateLayout
        Column order of the state.
    prior_sqrt_info : ndarray, shape (2, 2)
        Whitened Jacobian of the prior on pose 0 (its Jacobian is I, so this is ``P``).
    prior_residual : ndarray, shape (2,)
        Whitened prior residual ``P (0 - r_0(x0))`` [whitened units].
    odom_jacobians : ndarray, shape (n_poses - 1, 2, 4)
        Whitened blocks; columns 0:2 act on pose t, 2:4 on pose t+1.
    odom_residuals : ndarray, shape (n_poses - 1, 2)
        Whitened residuals ``W_o (z_t - h_o(x0))``.
    obs_pose_idx, obs_landmark_idx : ndarray of int, shape (n_obs,)
        Pose and landmark of each observation.
    obs_jacobians : ndarray, shape (n_obs, 2, 4)
        Whitened blocks; columns 0:2 act on the pose, 2:4 on the landmark.
    obs_residuals : ndarray, shape (n_obs, 2)
        Whitened residuals ``W_l (z_k - h_l(x0))``.

    Returns
    -------
    A : scipy.sparse.csr_array, shape (M, N)
    b : ndarray, shape (M,)
    """
    n_odom = layout.n_poses - 1
    odom_jacobians = np.asarray(odom_jacobians, dtype=float)
    obs_jacobians = np.asarray(obs_jacobians, dtype=float)
    n_obs = obs_jacobians.shape[0]
    assert odom_jacobians.shape == (n_odom, 2, 4), odom_jacobians.shape
    assert obs_jacobians.shape == (n_obs, 2, 4), obs_jacobians.shape
    assert np.shape(odom_residuals) == (n_odom, 2), np.shape(odom_residuals)
    assert np.shape(obs_residuals) == (n_obs, 2), np.shape(obs_residuals)
    assert np.shape(obs_pose_idx) == (n_obs,)
    assert np.shape(obs_landmark_idx) == (n_obs,)
    m_rows, n_cols = layout.n_rows(n_obs), layout.n_cols
    index = np.int32 if max(m_rows, n_cols) < 2**31 and 8 * m_rows < 2**31 else np.int64
    rows, cols, vals = _system_triplets(
        layout,
        prior_sqrt_info,
        odom_jacobians,
        obs_pose_idx,
        obs_landmark_idx,
        obs_jacobians,
        index,
    )
    A = _csr_from_row_ordered(rows, cols, vals, (m_rows, n_cols))
    b = np.concatenate(
        [
            np.asarray(prior_residual, dtype=float).reshape(2),
            np.asarray(odom_residuals, dtype=float).reshape(-1),
            np.asarray(obs_residuals, dtype=float).reshape(-1),
        ]
    )
    assert A.shape == (m_rows, n_cols)
    assert b.shape == (m_rows,)
    return A, b


def _system_triplets(
    layout: StateLayout,
    prior_sqrt_info: np.ndarray,
    odom_jacobians: np.ndarray,
    obs_pose_idx: np.ndarray,
    obs_landmark_idx: np.ndarray,
    obs_jacobians: np.ndarray,
    index: type[np.signedinteger],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row, column and value triplets of the whole system, in CSR order: the prior's 2x2
    block on rows 0:2 and pose 0; then odometry t = 0..n_odom-1 on rows 2 + 2t, acting on
    (pose t | pose t+1); then observation k on rows 2 n_poses + 2k, acting on (pose |
    landmark). Indices of dtype ``index``."""
    t = np.arange(layout.n_poses - 1)
    triplets = [
        _block_triplets(
            np.zeros(1, dtype=index),
            np.zeros(1, dtype=index),
            np.zeros(1, dtype=index),
            np.hstack([prior_sqrt_info, np.zeros((2, 2))])[None],
        ),
        _block_triplets(
            (2 + 2 * t).astype(index),
            layout.pose_columns(t).astype(index),
            layout.pose_columns(t + 1).astype(index),
            odom_jacobians,
        ),
        _block_triplets(
            (2 * layout.n_poses + 2 * np.arange(obs_jacobians.shape[0])).astype(index),
            layout.pose_columns(obs_pose_idx).astype(index),
            layout.landmark_columns(obs_landmark_idx).astype(index),
            obs_jacobians,
        ),
    ]
    rows, cols, vals = (np.concatenate(parts) for parts in zip(*triplets, strict=True))
    return rows, cols, vals


def _csr_from_row_ordered(
    rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, shape: tuple[int, int]
) -> scipy.sparse.csr_array:
    """CSR straight from triplets already in CSR order (rows ascending, and within a row the
    pose's columns before the next pose's or the landmark's): row pointers by counting, no
    sort."""
    indptr = np.zeros(shape[0] + 1, dtype=cols.dtype)
    np.cumsum(np.bincount(rows, minlength=shape[0]), out=indptr[1:])
    return scipy.sparse.csr_array((vals, cols, indptr), shape=shape)


_ENTRY_ROW = np.array([0, 0, 0, 0, 1, 1, 1, 1])
"""Row within a 2x4 block of each of its 8 entries, row-major."""
_ENTRY_COL = np.array([0, 1, 2, 3, 0, 1, 2, 3])
"""Column within a 2x4 block of each of its 8 entries, row-major."""


def _block_triplets(
    first_row: np.ndarray, first_col: np.ndarray, second_col: np.ndarray, blocks: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """COO triplets of ``n`` 2x4 blocks on rows ``first_row + (0, 1)`` and columns
    ``(first_col + (0, 1) | second_col + (0, 1))``; entries that are zero in every block
    (the off-diagonal of a diagonal Sigma^{-1/2}) are left out, as in the course's
    dense-then-CSR build: they would only add structural fill to A^T A."""
    n = len(blocks)
    flat = blocks.reshape(n, 8)
    shared = n > 0 and flat.strides[0] == 0  # one block broadcast to all (linear model)
    pattern = flat[0] != 0.0 if shared else np.any(flat, axis=0)
    stored = np.flatnonzero(pattern)
    k = stored.size
    rows = np.repeat(first_row, k) + np.tile(_ENTRY_ROW[stored].astype(first_row.dtype), n)
    cols = np.empty((n, k), dtype=first_row.dtype)
    for j, entry in enumerate(_ENTRY_COL[stored]):
        np.add(first_col if entry < 2 else second_col, entry % 2, out=cols[:, j])
    if shared:
        vals = np.broadcast_to(flat[0, stored], (n, k)).ravel()
    elif k == 8:
        vals = flat.ravel()
    else:
        vals = flat[:, stored].ravel()
    return rows, cols.ravel(), vals


def build_linear_system(
    dataset: Dataset, *, prior: PriorWeight = "unit"
) -> tuple[scipy.sparse.csr_array, np.ndarray]:
    """Whitened sparse system of the linear model, linearized at ``x0 = 0``.

    Parameters
    ----------
    dataset : Dataset
        A dataset with ``model == 'linear'``; full (non-diagonal) covariances are fine.
    prior : {'unit', 'odom'}
        Weight of the prior on pose 0 (see `PriorWeight`).

    Returns
    -------
    A : scipy.sparse.csr_array, shape (M, N)
        ``M = 2 (n_odom + 1) + 2 n_obs``, ``N = 2 (n_poses + n_landmarks)``; rows in the
        course order (prior, odometry, observations).
    b : ndarray, shape (M,)
        Whitened measurements [whitened units, dimensionless].

    Raises
    ------
    ValueError
        If the dataset is not linear (bearing-range needs Gauss-Newton).
    """
    if dataset.model != "linear":
        raise ValueError(
            f"{dataset.name} holds the {dataset.model} model; build_linear_system handles the "
            "linear model only (bearing-range is solved by Gauss-Newton: "
            "native.solvers.gauss_newton)"
        )
    w = whitening(dataset, prior)
    w_odom, w_lm = w.odometry, w.landmark
    h_odom = w_odom @ odometry_jacobian()  # (2, 4), the same for every odometry row
    h_obs = w_lm @ landmark_jacobian()
    n_odom, n_obs = dataset.n_odometry, dataset.n_observations
    # At x0 = 0 every prediction is 0, so the residual is the measurement itself.
    return assemble_whitened_system(
        dataset.layout,
        w.prior,
        np.zeros(2),
        np.broadcast_to(h_odom, (n_odom, 2, 4)),
        whiten(w_odom, dataset.odom),
        dataset.pose_idx,
        dataset.landmark_idx,
        np.broadcast_to(h_obs, (n_obs, 2, 4)),
        whiten(w_lm, dataset.measurements),
    )
