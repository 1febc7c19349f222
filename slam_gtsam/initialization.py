"""Default initial state for standalone GTSAM runs (written here, independently of native).

::

    r_0     = 0
    r_{t+1} = r_t + odom_t                                   chained odometry
    l_j     = r_i + (m1, m2)                  linear         from the first observation
    l_j     = r_i + range (cos bearing, sin bearing)   bearing-range   (i, j, bearing, range)

Comparisons pass the same explicit initial state to both pipelines instead.
"""

from __future__ import annotations

import numpy as np

from native.schema import Dataset


def initial_state(dataset: Dataset) -> np.ndarray:
    """Chained odometry and first-observation landmarks, shape (n_cols,) [m].

    A landmark that no observation sees stays at the origin (`check_constrained` reports it
    before any solve).
    """
    trajectory = np.zeros((dataset.n_poses, 2))
    trajectory[1:] = np.cumsum(dataset.odom, axis=0)
    landmarks = np.zeros((dataset.n_landmarks, 2))
    seen, first = np.unique(dataset.landmark_idx, return_index=True)
    robot = trajectory[dataset.pose_idx[first]]
    m = dataset.measurements[first]
    if dataset.model == "bearing_range":
        offset = m[:, 1:2] * np.column_stack([np.cos(m[:, 0]), np.sin(m[:, 0])])
    else:
        offset = m
    landmarks[seen] = robot + offset
    return dataset.layout.join(trajectory, landmarks)
