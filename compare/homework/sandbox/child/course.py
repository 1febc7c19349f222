"""The course API's reference functions, put in place of a student's for one call.

When a student function fails and a function it calls fails too, the grader calls it again
with the failing callees replaced by these (``substitute`` of a ``call`` or
``gauss_newton`` request, `compare.homework.checks.substitution`): if it then passes, its
failure was inherited. They follow the course's conventions (state ``x`` of shape (N,),
pose ``i`` at ``x[2i:2i+2]``, landmark ``j`` at ``x[2 n_poses + 2j : ...]``; bearing-range
measurements ``(atan2(dy, dx), |l - r|)``; residual bearings wrapped to [-π, π)) and agree
with GTSAM's ``BearingRange2D`` (tests/test_homework_substitution.py).

Imports only numpy and scipy: it runs in the student's process, beside their code.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def warp2pi(angle_rad: Any) -> Any:
    """Angles wrapped to [-π, π) [rad], elementwise."""
    return angle_rad - 2 * np.pi * np.floor((angle_rad + np.pi) / (2 * np.pi))


def odometry_estimation(x: np.ndarray, i: int) -> np.ndarray:
    """Predicted odometry ``r_{i+1} - r_i`` [m], shape (2,)."""
    return x[2 * (i + 1) : 2 * (i + 2)] - x[2 * i : 2 * (i + 1)]


def bearing_range_estimation(x: np.ndarray, i: int, j: int, n_poses: int) -> np.ndarray:
    """Predicted ``(bearing [rad], range [m])`` from pose ``i`` to landmark ``j``, (2,)."""
    d = x[2 * n_poses + 2 * j : 2 * n_poses + 2 * j + 2] - x[2 * i : 2 * i + 2]
    return np.array([np.arctan2(d[1], d[0]), np.hypot(d[0], d[1])])


def compute_meas_obs_jacobian(x: np.ndarray, i: int, j: int, n_poses: int) -> np.ndarray:
    """Jacobian (2, 4) of ``(bearing, range)`` w.r.t. ``(rx, ry, lx, ly)``."""
    dx, dy = x[2 * n_poses + 2 * j : 2 * n_poses + 2 * j + 2] - x[2 * i : 2 * i + 2]
    q = dx * dx + dy * dy
    s = np.sqrt(q)
    return np.array([[dy / q, -dx / q, -dy / q, dx / q], [-dx / s, -dy / s, dx / s, dy / s]])


def init_states(
    odoms: np.ndarray, observations: np.ndarray, n_poses: int, n_landmarks: int
) -> tuple[np.ndarray, np.ndarray]:
    """The course's start: poses (n_poses, 2) chained from the origin by the odometry, each
    landmark (n_landmarks, 2) placed by its first observation's bearing and range [m]."""
    traj = np.zeros((n_poses, 2))
    traj[1:] = np.cumsum(np.asarray(odoms, dtype=float), axis=0)
    landmarks = np.zeros((n_landmarks, 2))
    obs = np.asarray(observations, dtype=float)
    _, first = np.unique(obs[:, 1].astype(int), return_index=True)
    seen = obs[first]
    pose = traj[seen[:, 0].astype(int)]
    ray = np.column_stack([np.cos(seen[:, 2]), np.sin(seen[:, 2])])
    landmarks[seen[:, 1].astype(int)] = pose + seen[:, 3:4] * ray
    return traj, landmarks


def _inverse_sqrt(sigma: np.ndarray) -> np.ndarray:
    """``Σ^(-1/2)`` of a symmetric positive-definite (2, 2) ``sigma``."""
    w, v = np.linalg.eigh(np.asarray(sigma, dtype=float))
    return (v / np.sqrt(w)) @ v.T


def create_linear_system(
    x: np.ndarray,
    odoms: np.ndarray,
    observations: np.ndarray,
    sigma_odom: np.ndarray,
    sigma_observation: np.ndarray,
    n_poses: int,
    n_landmarks: int,
) -> tuple[Any, np.ndarray]:
    """Whitened ``(A csr (M, N), b (M,))`` of the bearing-range problem linearized at
    ``x``: prior ``I`` on pose 0 with ``b = -r_0``, odometry ``Σ_odom^(-1/2) [-I, I]``,
    observations ``Σ^(-1/2) H`` with the bearing residual wrapped."""
    from scipy.sparse import coo_matrix

    odoms = np.asarray(odoms, dtype=float)
    obs = np.asarray(observations, dtype=float)
    n_odom, n_obs = len(odoms), len(obs)
    M, N = 2 * (n_odom + 1) + 2 * n_obs, 2 * (n_poses + n_landmarks)
    w_odom, w_obs = _inverse_sqrt(sigma_odom), _inverse_sqrt(sigma_observation)
    rows, cols, vals = [], [], []
    b = np.zeros(M)

    def put(row: int, col_blocks: list[int], block: np.ndarray) -> None:
        c = [c0 + d for c0 in col_blocks for d in (0, 1)]
        rows.extend([row] * len(c) + [row + 1] * len(c))
        cols.extend(c + c)
        vals.extend(np.asarray(block).reshape(-1).tolist())

    put(0, [0], np.eye(2))
    b[0:2] = -x[0:2]
    step = w_odom @ np.hstack([-np.eye(2), np.eye(2)])
    for t in range(n_odom):
        put(2 + 2 * t, [2 * t, 2 * (t + 1)], step)
        b[2 + 2 * t : 4 + 2 * t] = w_odom @ (odoms[t] - odometry_estimation(x, t))
    for k in range(n_obs):
        i, j = int(obs[k, 0]), int(obs[k, 1])
        row = 2 * (n_odom + 1) + 2 * k
        put(row, [2 * i, 2 * n_poses + 2 * j], w_obs @ compute_meas_obs_jacobian(x, i, j, n_poses))
        residual = obs[k, 2:4] - bearing_range_estimation(x, i, j, n_poses)
        residual[0] = warp2pi(residual[0])
        b[row : row + 2] = w_obs @ residual
    return coo_matrix((vals, (rows, cols)), shape=(M, N)).tocsr(), b


def solve(A: Any, b: np.ndarray, method: str = "default") -> tuple[np.ndarray, None]:
    """The least-squares step ``x`` (N,) of ``min ‖A x - b‖²`` (normal equations, sparse
    LU; the same answer for every course ``method``), and no factor."""
    from scipy.sparse import csc_matrix
    from scipy.sparse.linalg import spsolve

    A = csc_matrix(A)
    b = np.asarray(b, dtype=float).reshape(-1)
    return np.asarray(spsolve(csc_matrix(A.T @ A), A.T @ b), dtype=float).reshape(-1), None


FUNCTIONS: dict[str, Any] = {
    "warp2pi": warp2pi,
    "odometry_estimation": odometry_estimation,
    "bearing_range_estimation": bearing_range_estimation,
    "compute_meas_obs_jacobian": compute_meas_obs_jacobian,
    "init_states": init_states,
    "create_linear_system": create_linear_system,
    "solve": solve,
}
"""Reference functions by their course name (``nonlinear.py``'s and ``solvers.solve``)."""


def references(names: Any) -> dict[str, Any]:
    """The reference functions for ``names`` (`FUNCTIONS`): what a ``substitute`` request
    puts in place of the student's for one call; ValueError for an unknown name."""
    unknown = [n for n in names if n not in FUNCTIONS]
    if unknown:
        raise ValueError(f"no reference function {', '.join(map(repr, unknown))}")
    return {n: FUNCTIONS[n] for n in names}


def vectorize_state(traj: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """The course's state ``[r_0, ..., r_{n-1}, l_0, ...]`` (N,) from (n, 2) and (m, 2)."""
    return np.concatenate([np.asarray(traj).reshape(-1), np.asarray(landmarks).reshape(-1)])
