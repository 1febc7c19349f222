"""Initial state for Gauss-Newton, the course's way.

Poses by chaining odometry from the origin; each landmark from its first observation in
file order::

    r_0 = 0,        r_{t+1} = r_t + odom_t
    l_j = r_i + z                               (linear: z = l - r)
    l_j = r_i + rho (cos theta, sin theta)      (bearing-range: z = (theta, rho))

where observation ``(i, j, z)`` is the first one of landmark ``j``.

Reference: CMU 16-833 "Linear and Nonlinear SLAM Solvers", ``init_states`` in nonlinear.py.
"""

from __future__ import annotations

import numpy as np

from ..schema.dataset import Dataset, DatasetError


def chain_odometry(odom: np.ndarray) -> np.ndarray:
    """Dead-reckoned trajectory starting at the origin.

    Parameters
    ----------
    odom : ndarray, shape (n_poses - 1, 2)
        Displacements ``r_{t+1} - r_t`` in the global frame [m].

    Returns
    -------
    ndarray, shape (n_poses, 2)
        ``r_0 = 0`` and cumulative sums [m].
    """
    odom = np.asarray(odom, dtype=float).reshape(-1, 2)
    return np.vstack([np.zeros((1, 2)), np.cumsum(odom, axis=0)])


def first_observations(dataset: Dataset) -> np.ndarray:
    """Index of each landmark's first observation in file order.

    Returns
    -------
    ndarray of int64, shape (n_landmarks,)

    Raises
    ------
    DatasetError
        Naming the landmarks no observation sees (they have no initial value, and make the
        system rank-deficient; `native.schema.dataset.load` rejects them unless dropped).
    """
    first = np.full(dataset.n_landmarks, -1, dtype=np.int64)
    # Reverse assignment: for repeated indices the last write wins, i.e. the first row.
    order = np.arange(dataset.n_observations - 1, -1, -1)
    first[dataset.landmark_idx[order]] = order
    missing = np.flatnonzero(first < 0)
    if missing.size:
        shown = ", ".join(str(int(j)) for j in missing[:10]) + (" ..." if missing.size > 10 else "")
        raise DatasetError(
            f"{dataset.name}: {missing.size} landmark(s) never observed (indices {shown}): "
            "no initial value and a rank-deficient system; drop them (--drop-unobserved)"
        )
    return first


def initial_state(dataset: Dataset) -> np.ndarray:
    """The course's initial estimate (see the module docstring).

    Parameters
    ----------
    dataset : Dataset
        Linear or bearing-range.

    Returns
    -------
    ndarray, shape (n_cols,)
        State ``[poses, landmarks]`` in `native.schema.dataset.StateLayout` order [m].

    Raises
    ------
    DatasetError
        If a landmark is never observed.
    """
    trajectory = chain_odometry(dataset.odom)
    first = first_observations(dataset)
    robot = trajectory[dataset.pose_idx[first]]
    z = dataset.measurements[first]
    if dataset.model == "bearing_range":
        offset = z[:, 1:2] * np.column_stack([np.cos(z[:, 0]), np.sin(z[:, 0])])
    else:
        offset = z
    return dataset.layout.join(trajectory, robot + offset)
