"""Linear 2D SLAM of the course API (a reference implementation for slam-xcheck's tests).

Rows: the prior on pose 0, then one 2-row block per odometry, then per observation.
"""

import argparse

import matplotlib.pyplot as plt
import numpy as np
import scipy.linalg
from scipy.sparse import coo_matrix
from solvers import *  # noqa: F403
from utils import *  # noqa: F403


def create_linear_system(odoms, observations, sigma_odom, sigma_observation, n_poses, n_landmarks):
    """Whitened (A, b) of the linear problem; A is (M, N) sparse, b is (M,)."""
    n_odom = len(odoms)
    n_obs = len(observations)
    M = (n_odom + 1) * 2 + n_obs * 2
    N = n_poses * 2 + n_landmarks * 2

    sqrt_inv_odom = np.linalg.inv(scipy.linalg.sqrtm(sigma_odom))
    sqrt_inv_obs = np.linalg.inv(scipy.linalg.sqrtm(sigma_observation))

    rows, cols, vals = [], [], []
    b = np.zeros((M,))

    # Prior anchoring pose 0 at the origin.
    rows.append(np.array([0, 1]))
    cols.append(np.array([0, 1]))
    vals.append(np.ones(2))

    def add_blocks(first_row, first_cols, second_cols, W):
        # Two-row blocks W @ [-I, I] at columns (first_cols, second_cols).
        k = len(first_row)
        H = np.hstack([-W, W])  # (2, 4)
        r = first_row[:, None, None] + np.arange(2)[None, :, None]
        c = np.concatenate(
            [first_cols[:, None] + np.arange(2), second_cols[:, None] + np.arange(2)], axis=1
        )
        rows.append(np.broadcast_to(r, (k, 2, 4)).reshape(-1))
        cols.append(np.broadcast_to(c[:, None, :], (k, 2, 4)).reshape(-1))
        vals.append(np.broadcast_to(H, (k, 2, 4)).reshape(-1))

    t = np.arange(n_odom)
    odom_rows = 2 + 2 * t
    add_blocks(odom_rows, 2 * t, 2 * (t + 1), sqrt_inv_odom)
    b[2 : 2 + 2 * n_odom] = (np.asarray(odoms) @ sqrt_inv_odom.T).reshape(-1)

    pose = observations[:, 0].astype(int)
    landmark = observations[:, 1].astype(int)
    obs_rows = 2 * (n_odom + 1) + 2 * np.arange(n_obs)
    add_blocks(obs_rows, 2 * pose, 2 * n_poses + 2 * landmark, sqrt_inv_obs)
    b[2 * (n_odom + 1) :] = (observations[:, 2:4] @ sqrt_inv_obs.T).reshape(-1)

    A = coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(M, N)
    )
    return A.tocsr(), b


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("data", default="../data/2d_linear.npz")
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
    A, b = create_linear_system(
        data["odom"],
        data["observations"],
        data["sigma_odom"],
        data["sigma_landmark"],
        n_poses,
        n_landmarks,
    )
    for method in args.method:
        x, R = solve(A, b, method)  # noqa: F405
        if R is not None:
            plt.spy(R)
            plt.show()
        traj, landmarks = devectorize_state(x, n_poses)  # noqa: F405
        plot_traj_and_landmarks(traj, landmarks, gt_traj, gt_landmarks)  # noqa: F405
