"""Chordal initialization of a planar pose graph: rotations first, then translations, each a
sparse linear least-squares problem (any `native.solvers.registry` method).

Rotations. Each heading is a unit vector ``r_i = (cos th_i, sin th_i)``; a relative-pose
measurement ``z`` says ``r_j = R(z_th) r_i``, linear in the ``r``. Relaxing ``|r_i| = 1``,
solve::

    min  sum_k kappa_k || r_j - R(z_th,k) r_i ||^2 ,     r_0 = (cos th_0, sin th_0) fixed

with ``kappa_k = Omega_k[2, 2]`` (the rotational information), then ``th_i = atan2(r_i)``.

Translations. With the headings fixed every factor is linear in positions::

    t_j - t_i = R(th_i) z_xy                    relative pose, weight Omega_k[:2, :2]
    l   - t_i = R(th_i) z                       landmark in robot frame, weight Omega_k
    l   - t_i = z_r (cos(th_i + z_b), sin(..))  bearing-range, isotropic weight 1 / sigma_r^2

with ``t_0`` fixed. No iteration, no start needed: it is what LM or GN start from when
odometry chaining drifts too far (victoria_park).

Reference: L. Carlone et al., "Initialization techniques for 3D SLAM: a survey on rotation
estimation and its use in pose graph optimization", ICRA 2015 (chordal relaxation); the
translation step as in GTSAM's ``InitializePose`` / LAGO.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse

from ..schema.pose_graph import PoseGraph
from ..solvers.registry import SolverName, solve
from . import se2


def _weighted_rows(
    first: np.ndarray,
    second: np.ndarray,
    block_first: np.ndarray,
    block_second: np.ndarray,
    sqrt_w: np.ndarray,
    rhs: np.ndarray,
    n_cols: int,
) -> tuple[scipy.sparse.coo_array, np.ndarray]:
    """Rows ``W^(1/2) [B1 x_first + B2 x_second] = W^(1/2) rhs`` (2 per measurement) for
    2-vector unknowns; ``first``/``second`` are first columns (k,), blocks and ``sqrt_w``
    (k, 2, 2)."""
    k = first.shape[0]
    rows_block = 2 * np.arange(k)[:, None] + np.arange(2)
    rows, cols, vals = [], [], []
    for cols0, block in ((first, block_first), (second, block_second)):
        b = sqrt_w @ block
        rows.append(np.broadcast_to(rows_block[:, :, None], (k, 2, 2)).ravel())
        cols.append(np.broadcast_to((cols0[:, None] + np.arange(2))[:, None, :], (k, 2, 2)).ravel())
        vals.append(b.ravel())
    A = scipy.sparse.coo_array(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(2 * k, n_cols),
    )
    return A, np.einsum("kij,kj->ki", sqrt_w, rhs).ravel()


def _solve_anchored(
    parts: list[tuple[scipy.sparse.coo_array, np.ndarray]],
    n_cols: int,
    anchor: np.ndarray,
    method: SolverName | str,
) -> np.ndarray:
    """Least squares over all columns but the first two, which are held at ``anchor``."""
    A = scipy.sparse.vstack([p[0] for p in parts], format="csc")
    b = np.concatenate([p[1] for p in parts])
    b = b - A[:, :2] @ anchor
    x = solve(scipy.sparse.csr_array(A[:, 2:]), b, method).x
    return np.concatenate([anchor, x])


def chordal_rotations(
    graph: PoseGraph, heading0: float = 0.0, method: SolverName | str = "cholmod"
) -> np.ndarray:
    """Headings (n_poses,) [rad] of the chordal relaxation, pose 0 held at ``heading0``."""
    rp = graph.relative_pose
    n = graph.n_poses
    kappa = np.sqrt(rp.information[:, 2, 2])
    sqrt_w = kappa[:, None, None] * np.eye(2)
    eye = np.broadcast_to(np.eye(2), (rp.size, 2, 2))
    part = _weighted_rows(
        2 * rp.i, 2 * rp.j, -se2.rotation(rp.z[:, 2]), eye, sqrt_w, np.zeros((rp.size, 2)), 2 * n
    )
    anchor = np.array([np.cos(heading0), np.sin(heading0)])
    r = _solve_anchored([part], 2 * n, anchor, method).reshape(n, 2)
    return np.arctan2(r[:, 1], r[:, 0])


def chordal_initialization(
    graph: PoseGraph,
    pose0: np.ndarray | None = None,
    method: SolverName | str = "cholmod",
) -> tuple[np.ndarray, np.ndarray]:
    """Poses (n_poses, 3) and landmarks (n_landmarks, 2) from the two linear steps.

    Parameters
    ----------
    graph : PoseGraph
    pose0 : ndarray, shape (3,), optional
        Where pose 0 is held; default the file's pose 0, else the origin.
    method : str
        Linear solver of both steps (`native.solvers.registry.METHODS`).
    """
    if pose0 is None:
        pose0 = graph.poses[0] if graph.poses is not None else np.zeros(3)
    theta = chordal_rotations(graph, float(pose0[2]), method)
    n, m = graph.n_poses, graph.n_landmarks
    n_cols = 2 * (n + m)
    parts = []
    eye = np.eye(2)
    rp = graph.relative_pose
    if rp.size:
        w = np.linalg.cholesky(rp.information[:, :2, :2]).swapaxes(-1, -2)
        rhs = se2.transform_from(
            np.column_stack([np.zeros((rp.size, 2)), theta[rp.i]]), rp.z[:, :2]
        )
        eye_k = np.broadcast_to(eye, (rp.size, 2, 2))
        parts.append(_weighted_rows(2 * rp.i, 2 * rp.j, -eye_k, eye_k, w, rhs, n_cols))
    for table, bearing_range in ((graph.landmark_xy, False), (graph.bearing_range, True)):
        if not table.size:
            continue
        if bearing_range:
            local = table.z[:, 1:2] * np.column_stack(
                [np.cos(table.z[:, 0]), np.sin(table.z[:, 0])]
            )
            w = np.sqrt(table.information[:, 1, 1])[:, None, None] * eye
        else:
            local = table.z
            w = np.linalg.cholesky(table.information).swapaxes(-1, -2)
        rhs = se2.transform_from(
            np.column_stack([np.zeros((table.size, 2)), theta[table.i]]), local
        )
        eye_k = np.broadcast_to(eye, (table.size, 2, 2))
        parts.append(_weighted_rows(2 * table.i, 2 * (n + table.j), -eye_k, eye_k, w, rhs, n_cols))
    x = _solve_anchored(parts, n_cols, np.asarray(pose0[:2], dtype=float), method)
    positions = x.reshape(-1, 2)
    poses = np.column_stack([positions[:n], se2.wrap_angle(theta)])
    return poses, positions[n:].copy()
