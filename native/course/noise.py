"""Whitening: the square root of the information matrix of a Gaussian measurement.

The course whitens with the *symmetric* square root::

    sqrt_information(Sigma) = Sigma^{-1/2} = V diag(1/sqrt(w)) V^T,   Sigma = V diag(w) V^T

so that ``W^T W = Sigma^{-1}``. GTSAM uses an upper-triangular Cholesky factor ``R`` with
``R^T R = Sigma^{-1}`` instead: whitened rows differ for non-diagonal Sigma, while
``A_i^T A_i``, ``A_i^T b_i``, the estimate and the cost do not.
"""

from __future__ import annotations

import numpy as np


def sqrt_information(sigma: np.ndarray) -> np.ndarray:
    """Symmetric inverse square root of a covariance.

    Parameters
    ----------
    sigma : ndarray, shape (d, d)
        Symmetric positive-definite covariance.

    Returns
    -------
    ndarray, shape (d, d)
        ``W = Sigma^{-1/2}``, symmetric, with ``W @ sigma @ W = I``.

    Raises
    ------
    ValueError
        If ``sigma`` is not square, symmetric and positive definite.
    """
    sigma = np.asarray(sigma, dtype=float)
    if sigma.ndim != 2 or sigma.shape[0] != sigma.shape[1]:
        raise ValueError(f"covariance must be square, got shape {sigma.shape}")
    if not np.all(np.abs(sigma - sigma.T) <= 1e-12 * np.abs(sigma.T)):  # allclose, cheaper
        raise ValueError("covariance is not symmetric")
    w, v = np.linalg.eigh(0.5 * (sigma + sigma.T))
    if w[0] <= 0.0:
        raise ValueError(f"covariance is not positive definite (smallest eigenvalue {w[0]:.3g})")
    return (v / np.sqrt(w)) @ v.T


def whiten(sqrt_info: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Apply a whitening matrix to a stack of residuals or Jacobian blocks.

    Parameters
    ----------
    sqrt_info : ndarray, shape (d, d)
        Whitening matrix ``W`` (e.g. from `sqrt_information`).
    rows : ndarray, shape (n, d) or (n, d, k)
        ``n`` residual vectors, or ``n`` Jacobian blocks with ``k`` columns.

    Returns
    -------
    ndarray, same shape as ``rows``
        ``W @ rows[i]`` for every ``i`` (a new array; for blocks, a transposed view of a
        ``(d, n, k)`` one, so that ``out[:, i]`` is contiguous).
    """
    rows = np.asarray(rows, dtype=float)
    if rows.ndim == 2:
        return rows @ sqrt_info.T
    n, d, k = rows.shape
    # One (d, d) @ (d, n k) product: far fewer passes than a batched matmul of n tiny blocks.
    stacked = np.ascontiguousarray(rows.transpose(1, 0, 2)).reshape(d, n * k)
    return (sqrt_info @ stacked).reshape(d, n, k).transpose(1, 0, 2)  # block i: [:, i] contiguous
