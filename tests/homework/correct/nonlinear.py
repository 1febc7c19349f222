"""Bearing-range 2D SLAM of the course API (a reference implementation for slam-xcheck's tests).

The robot always faces +x; a landmark measurement is (bearing, range) =
(atan2(ly - ry, lx - rx), |l - r|). Residual bearings are wrapped to [-pi, pi).
"""

import argparse

import matplotlib.pyplot as plt
import numpy as np
import scipy.linalg
from scipy.sparse import coo_matrix
from solvers import *  # noqa: F403
from utils import *  # noqa: F403


def warp2pi(angle_rad):
    """Wrap an angle (or an array of them) to [-pi, pi)."""
    return angle_rad - 2 * np.pi * np.floor((angle_rad + np.pi) / (2 * np.pi))


def init_states(odoms, observations, n_poses, n_landmarks):
    """Dead-reckoned poses; each landmark placed by its first observation."""
    traj = np.zeros((n_poses, 2))
    traj[1:] = np.cumsum(odoms, axis=0)
    landmarks = np.zeros((n_landmarks, 2))
    landmark = observations[:, 1].astype(int)
    _, first = np.unique(landmark, return_index=True)
    obs = observations[first]
    pose = traj[obs[:, 0].astype(int)]
    theta, d = obs[:, 2], obs[:, 3]
    landmarks[obs[:, 1].astype(int)] = pose + d[:, None] * np.column_stack(
        [np.cos(theta), np.sin(theta)]
    )
    return traj, landmarks


def odometry_estimation(x, i):
    """Predicted odometry from pose i to pose i + 1, shape (2,)."""
    return x[2 * (i + 1) : 2 * (i + 2)] - x[2 * i : 2 * (i + 1)]


def bearing_range_estimation(x, i, j, n_poses):
    """Predicted (bearing, range) from pose i to landmark j, shape (2,)."""
    r = x[2 * i : 2 * i + 2]
    l = x[2 * n_poses + 2 * j : 2 * n_poses + 2 * j + 2]  # noqa: E741
    d = l - r
    return np.array([np.arctan2(d[1], d[0]), np.sqrt(d @ d)])


def compute_meas_obs_jacobian(x, i, j, n_poses):
    """Jacobian (2, 4) of (bearing, range) w.r.t. (rx, ry, lx, ly)."""
    r = x[2 * i : 2 * i + 2]
    l = x[2 * n_poses + 2 * j : 2 * n_poses + 2 * j + 2]  # noqa: E741
    dx, dy = l - r
    q = dx * dx + dy * dy
    s = np.sqrt(q)
    return np.array(
        [
            [dy / q, -dx / q, -dy / q, dx / q],
            [-dx / s, -dy / s, dx / s, dy / s],
        ]
    )


def create_linear_system(
    x, odoms, observations, sigma_odom, sigma_observation, n_poses, n_landmarks
):
    """Whitened (A, b) of the problem linearized at x; A is (M, N) sparse, b is (M,)."""
    n_odom = len(odoms)
    n_obs = len(observations)
    M = (n_odom + 1) * 2 + n_obs * 2
    N = n_poses * 2 + n_landmarks * 2

    sqrt_inv_odom = np.linalg.inv(scipy.linalg.sqrtm(sigma_odom))
    sqrt_inv_obs = np.linalg.inv(scipy.linalg.sqrtm(sigma_observation))

    rows, cols, vals = [], [], []
    b = np.zeros((M,))

    def put(row, col_blocks, block):
        # block (2, 2 * len(col_blocks)) at rows row..row+1 and the given 2-column blocks.
        c = [c0 + d for c0 in col_blocks for d in (0, 1)]
        rows.extend([row] * len(c) + [row + 1] * len(c))
        cols.extend(c + c)
        vals.extend(np.asarray(block).reshape(-1).tolist())

    # Prior anchoring pose 0 at the origin.
    put(0, [0], np.eye(2))
    b[0:2] = -x[0:2]

    H_odom = np.hstack([-np.eye(2), np.eye(2)])
    for t in range(n_odom):
        row = 2 + 2 * t
        put(row, [2 * t, 2 * (t + 1)], sqrt_inv_odom @ H_odom)
        b[row : row + 2] = sqrt_inv_odom @ (odoms[t] - odometry_estimation(x, t))

    for k in range(n_obs):
        i = int(observations[k, 0])
        j = int(observations[k, 1])
        row = 2 * (n_odom + 1) + 2 * k
        H = compute_meas_obs_jacobian(x, i, j, n_poses)
        put(row, [2 * i, 2 * n_poses + 2 * j], sqrt_inv_obs @ H)
        residual = observations[k, 2:4] - bearing_range_estimation(x, i, j, n_poses)
        residual[0] = warp2pi(residual[0])
        b[row : row + 2] = sqrt_inv_obs @ residual

    A = coo_matrix((vals, (rows, cols)), shape=(M, N))
    return A.tocsr(), b


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("data", default="../data/2d_nonlinear.npz")
    parser.add_argument(
        "--method",
        nargs="+",
        default=["default"],
        choices=["default", "pinv", "qr", "lu", "qr_colamd", "lu_colamd"],
    )
    args = parser.parse_args()

    data = np.load(args.data)
    gt_traj = data["gt_traj"]
    gt_landmarks = data["gt_landmarks"]
    n_poses = len(gt_traj)
    n_landmarks = len(gt_landmarks)
    odom = data["odom"]
    observations = data["observations"]
    sigma_odom = data["sigma_odom"]
    sigma_landmark = data["sigma_landmark"]

    for method in args.method:
        traj, landmarks = init_states(odom, observations, n_poses, n_landmarks)
        x = vectorize_state(traj, landmarks)  # noqa: F405
        for _ in range(10):
            A, b = create_linear_system(
                x, odom, observations, sigma_odom, sigma_landmark, n_poses, n_landmarks
            )
            dx, _ = solve(A, b, method)  # noqa: F405
            x = x + dx
        traj, landmarks = devectorize_state(x, n_poses)  # noqa: F405
        plot_traj_and_landmarks(traj, landmarks, gt_traj, gt_landmarks)  # noqa: F405
        plt.show()
