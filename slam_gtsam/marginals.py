"""Marginal covariances of chosen poses and landmarks from `gtsam.Marginals` (2×2 blocks).

GTSAM eliminates the graph linearized at ``x`` (multifrontal Cholesky, COLAMD) and reads
the marginals from the Bayes tree, through ``jointMarginalCovariance`` over chunks of
`MARGINAL_CHUNK` variables (the diagonal blocks of each joint). For bearing-range poses the
3×3 ``Pose2`` marginal is cut to its (x, y) block; with the heading held by σθ = 1e-6 rad
that block is the course's (x, y) marginal (a hard constraint would make GTSAM's pose blocks
zero or wrong; see `GtsamConfig.heading_sigma`).
"""

from __future__ import annotations

import gtsam
import numpy as np

from native.schema import Dataset, MarginalBlocks, marginal_ids

from .config import HEADING_SIGMA, PriorWeight
from .errors import check_constrained, gtsam_errors
from .graph import FactorGraph, build_graph
from .keys import landmark_key
from .values import values_from_state

MARGINAL_CHUNK = 200
"""Variables per ``jointMarginalCovariance`` call. Measured on ``2d_linear`` (all 1100
variables): per-key ``marginalCovariance`` 8.1 s, chunks of 200 2.2 s, one joint of all
2.2 s; chunking keeps the dense joint at most 400 x 400 (600 x 600 with Pose2)."""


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
) -> MarginalBlocks:
    """Marginal covariances at ``x`` (the estimate) with `gtsam.Marginals`.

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

    Returns
    -------
    MarginalBlocks
    """
    check_constrained(dataset)
    pose_ids = marginal_ids(pose_ids, dataset.n_poses, "pose id")
    landmark_ids = marginal_ids(landmark_ids, dataset.n_landmarks, "landmark id")
    fg = graph
    if fg is None:
        fg = build_graph(
            dataset,
            prior,
            heading_sigma=heading_sigma,
            odometry_heading_sigma=odometry_heading_sigma,
        )
    keys = np.concatenate([pose_ids, np.asarray(landmark_key(landmark_ids, dataset.n_poses))])
    with gtsam_errors(dataset, "computing marginals"):
        result = gtsam.Marginals(fg.graph, values_from_state(dataset, x))
        blocks = _diagonal_blocks(result, keys.tolist())
    poses = blocks[: pose_ids.size].reshape(-1, 2, 2)
    landmarks = blocks[pose_ids.size :].reshape(-1, 2, 2)
    return MarginalBlocks(pose_ids, poses, landmark_ids, landmarks)


def _diagonal_blocks(result: gtsam.Marginals, keys: list[int]) -> np.ndarray:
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
