"""Marginal covariances of chosen poses and landmarks from GTSAM's elimination (2×2 blocks).

GTSAM eliminates the graph linearized at ``x`` (multifrontal Cholesky, COLAMD: what
``gtsam.Marginals`` does), and the blocks are read from the triangular factor ``R`` of that
Bayes tree (`slam_gtsam.factor.triangular_factor`)::

    Rᵀ R = Pᵀ H P                       H: the information matrix (θ columns included)
    Rᵀ Y = Pᵀ E                         E: unit columns of the wanted variables
    Σ_v = Y_vᵀ Y_v                      (Y_v: the two columns of variable v)

one forward triangular solve per wanted column, in chunks of `MARGINAL_CHUNK` variables.
``method="bayes_tree"`` asks ``gtsam.Marginals`` instead (``jointMarginalCovariance`` over
the same chunks): GTSAM's own marginalization, ~3× slower on ``2d_linear``; a test holds
the two equal. For bearing-range poses the 3×3 ``Pose2`` marginal is cut to its (x, y)
block; with the heading held by σθ = 1e-6 rad that block is the course's (x, y) marginal
(a hard constraint would make GTSAM's pose blocks zero or wrong; see
`GtsamConfig.heading_sigma`).
"""

from __future__ import annotations

from typing import Literal

import gtsam
import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from native.dataset import Dataset, MarginalBlocks

from .config import HEADING_SIGMA, PriorWeight
from .errors import check_constrained, gtsam_errors
from .factor import factor_columns, triangular_factor
from .graph import FactorGraph, build_graph
from .keys import landmark_key
from .optimize import eliminate, ordering_for
from .values import values_from_state

MarginalMethod = Literal["factor", "bayes_tree"]
"""How the blocks are read from GTSAM's elimination: triangular solves with its ``R``
(``factor``), or ``gtsam.Marginals`` (``bayes_tree``)."""

MARGINAL_CHUNK = 200
"""Variables per batch of solves (``factor``) or per ``jointMarginalCovariance`` call
(``bayes_tree``). Measured on ``2d_linear`` (all 1100 variables) with ``bayes_tree``:
per-key ``marginalCovariance`` 8.1 s, chunks of 200 2.2 s, one joint of all 2.2 s; chunking
keeps the dense joint at most 400 x 400 (600 x 600 with Pose2), and the right-hand sides
of ``factor`` at 400 columns."""


def marginals(
    dataset: Dataset,
    x: np.ndarray,
    pose_ids: np.ndarray | None = None,
    landmark_ids: np.ndarray | None = None,
    prior: PriorWeight = "unit",
    *,
    heading_sigma: float = HEADING_SIGMA,
    odometry_heading_sigma: float = HEADING_SIGMA,
    graph: FactorGraph | None = None,
    method: MarginalMethod = "factor",
) -> MarginalBlocks:
    """Marginal covariances at ``x`` (the estimate) from GTSAM's elimination.

    Parameters
    ----------
    dataset : Dataset
    x : ndarray, shape (n_cols,)
        Linearization point in native order [m], normally the solution.
    pose_ids, landmark_ids : array_like of int, optional
        Which poses/landmarks; None means all of them.
    prior : {'unit', 'odom'}
    heading_sigma, odometry_heading_sigma : float
        Bearing-range heading hold (`GtsamConfig` fields of the same names).
    graph : FactorGraph, optional
        ``build_graph(dataset, prior, heading_sigma=..., odometry_heading_sigma=...)``
        already built (it is not modified); built here otherwise.
    method : {'factor', 'bayes_tree'}
        See `MarginalMethod`.

    Returns
    -------
    MarginalBlocks
    """
    check_constrained(dataset)
    pose_ids = _ids(pose_ids, dataset.n_poses, "pose")
    landmark_ids = _ids(landmark_ids, dataset.n_landmarks, "landmark")
    fg = graph
    if fg is None:
        fg = build_graph(
            dataset,
            prior,
            heading_sigma=heading_sigma,
            odometry_heading_sigma=odometry_heading_sigma,
        )
    keys = np.concatenate([pose_ids, np.asarray(landmark_key(landmark_ids, dataset.n_poses))])
    values = values_from_state(dataset, x)
    with gtsam_errors(dataset, "computing marginals"):
        if method == "bayes_tree":
            blocks = _joint_blocks(gtsam.Marginals(fg.graph, values), keys.tolist())
        else:
            blocks = _factor_blocks(dataset, fg.graph.linearize(values), keys)
    poses = blocks[: pose_ids.size].reshape(-1, 2, 2)
    landmarks = blocks[pose_ids.size :].reshape(-1, 2, 2)
    return MarginalBlocks(pose_ids, poses, landmark_ids, landmarks)


def _ids(ids: np.ndarray | None, n: int, what: str) -> np.ndarray:
    if ids is None:
        return np.arange(n, dtype=np.int64)
    out = np.asarray(ids, dtype=np.int64).reshape(-1)
    bad = (out < 0) | (out >= n)
    if bad.any():
        raise ValueError(f"{what} id {int(out[bad][0])} out of range [0, {n})")
    return out


def _factor_blocks(
    dataset: Dataset, linear: gtsam.GaussianFactorGraph, keys: np.ndarray
) -> np.ndarray:
    """(x, y) marginal covariance of each key from ``R`` of a COLAMD multifrontal Cholesky
    elimination of ``linear``; shape (len(keys), 2, 2)."""
    ordering = ordering_for("colamd", dataset, linear)
    R = triangular_factor(dataset, eliminate(linear, ordering, "multifrontal_cholesky"), ordering)
    # Rᵀ is lower-triangular; SuperLU of a triangular matrix in its natural order without
    # pivoting is the matrix itself (L = I), so its transposed solve is the forward solve.
    lu = scipy.sparse.linalg.splu(
        R.tocsc(), permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
    )
    native_cols = factor_columns(dataset, ordering)
    position = np.empty(2 * (dataset.n_poses + dataset.n_landmarks), dtype=np.int64)
    position[native_cols[native_cols >= 0]] = np.flatnonzero(native_cols >= 0)
    out = np.empty((keys.size, 2, 2))
    for start in range(0, keys.size, MARGINAL_CHUNK):
        chunk = keys[start : start + MARGINAL_CHUNK]
        rows = position[(2 * chunk[:, None] + np.arange(2)).ravel()]  # (2k,) factor columns
        rhs = np.zeros((R.shape[0], rows.size), order="F")
        rhs[rows, np.arange(rows.size)] = 1.0
        Y = lu.solve(rhs, trans="T").reshape(R.shape[0], chunk.size, 2)
        out[start : start + chunk.size] = np.einsum("nka,nkb->kab", Y, Y)
    return out


def _joint_blocks(result: gtsam.Marginals, keys: list[int]) -> np.ndarray:
    """(x, y) marginal covariance of each key, shape (len(keys), 2, 2)."""
    out = np.empty((len(keys), 2, 2))
    unique = sorted(set(keys))
    found: dict[int, np.ndarray] = {}
    for start in range(0, len(unique), MARGINAL_CHUNK):
        chunk = unique[start : start + MARGINAL_CHUNK]
        joint = result.jointMarginalCovariance(chunk)
        for key in chunk:
            found[key] = joint.at(key, key)[:2, :2]
    for row, key in enumerate(keys):
        out[row] = found[key]
    return out
