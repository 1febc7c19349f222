"""Marginal covariances of a pose-graph estimate: diagonal blocks of ``(A^T A)^{-1}`` at the
estimate, in the tangent coordinates of `native.schema.pose_graph.PoseGraphLayout` (a pose's
``(dx, dy, dtheta)`` in its own frame, as GTSAM's ``Marginals`` reports them)::

    Sigma_i = [(A^T A)^{-1}]_{ii}      A: whitened Jacobian at the estimate

One sparse LU of ``A^T A`` (SuperLU, COLAMD on the symmetric pattern), then its solves for
the requested variables' columns only, in chunks: the full inverse is never formed. With a
fixed gauge pose 0 is not a variable and its covariance is zero.

Reference: GTSAM ``Marginals::marginalCovariance`` (the same quantity, from its Bayes tree).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from .linearization import WhitenedGraph, linearize

CHUNK = 512
"""Right-hand sides solved at once (memory ``n_cols x CHUNK`` doubles)."""


def marginal_covariances(
    wg: WhitenedGraph,
    poses: np.ndarray,
    landmarks: np.ndarray,
    pose_indices: np.ndarray | None = None,
    landmark_indices: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Marginal covariances of the selected poses (p, 3, 3) and landmarks (q, 2, 2).

    Parameters
    ----------
    wg : WhitenedGraph
    poses : ndarray, shape (n_poses, 3)
        The estimate (linearization point).
    landmarks : ndarray, shape (n_landmarks, 2)
    pose_indices, landmark_indices : ndarray of int, optional
        Which variables; default all of them.

    Returns
    -------
    pose_cov : ndarray, shape (p, 3, 3)  [m^2, m rad, rad^2]
    landmark_cov : ndarray, shape (q, 2, 2)  [m^2]
    """
    g = wg.graph
    layout = g.layout
    pi = np.arange(g.n_poses) if pose_indices is None else np.asarray(pose_indices, np.int64)
    li = np.arange(g.n_landmarks) if landmark_indices is None else np.asarray(landmark_indices)
    A, _ = linearize(wg, poses, landmarks)
    AtA = scipy.sparse.csc_array(A.T @ A)
    lu = scipy.sparse.linalg.splu(AtA, permc_spec="MMD_AT_PLUS_A")
    shift = 3 if wg.n_cols != layout.n_cols else 0  # fixed gauge: pose 0 is not a column
    blocks = [(c, 3) for c in layout.pose_columns(pi)] + [
        (c, 2) for c in layout.landmark_columns(li)
    ]
    out: list[np.ndarray] = []
    for start in range(0, len(blocks), CHUNK // 3):
        chunk = blocks[start : start + CHUNK // 3]
        cols = [c - shift + k for c, w in chunk for k in range(w) if c - shift + k >= 0]
        rhs = np.zeros((AtA.shape[0], len(cols)))
        rhs[cols, np.arange(len(cols))] = 1.0
        sol = lu.solve(rhs) if cols else rhs
        position = {col: n for n, col in enumerate(cols)}
        for c, w in chunk:
            block = np.zeros((w, w))
            idx = [c - shift + k for k in range(w)]
            if idx[0] >= 0:
                block = sol[np.ix_(idx, [position[i] for i in idx])]
            out.append(0.5 * (block + block.T))
    pose_cov = np.array(out[: len(pi)]).reshape(len(pi), 3, 3)
    landmark_cov = np.array(out[len(pi) :]).reshape(len(li), 2, 2)
    return pose_cov, landmark_cov
