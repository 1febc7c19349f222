"""State helpers of the course API (a reference implementation written for slam-xcheck's tests)."""

import matplotlib.pyplot as plt
import numpy as np


def vectorize_state(traj, landmarks):
    """Stack robot positions (n_poses, 2) and landmarks (n_landmarks, 2) into one vector."""
    return np.concatenate(
        (np.asarray(traj, dtype=float).reshape(-1), np.asarray(landmarks, dtype=float).reshape(-1))
    )


def devectorize_state(x, n_poses):
    """Split a state vector into robot positions (n_poses, 2) and landmarks (-1, 2)."""
    x = np.asarray(x, dtype=float).reshape(-1)
    return x[: 2 * n_poses].reshape(-1, 2), x[2 * n_poses :].reshape(-1, 2)


def plot_traj_and_landmarks(traj, landmarks, gt_traj, gt_landmarks, p_init=None):
    """Estimate against ground truth, as the course scripts plot it."""
    plt.plot(gt_traj[:, 0], gt_traj[:, 1], "b-", label="gt trajectory")
    plt.scatter(gt_landmarks[:, 0], gt_landmarks[:, 1], c="b", marker="+", label="gt landmarks")
    plt.plot(traj[:, 0], traj[:, 1], "r-", label="trajectory")
    plt.scatter(
        landmarks[:, 0], landmarks[:, 1], s=30, facecolors="none", edgecolors="r", label="landmarks"
    )
    plt.legend()
    plt.show()
