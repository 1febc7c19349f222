"""Conversion between native state vectors and `gtsam.Values` (numpy at the edges).

Linear model: every pose and landmark is a ``Point2``. Bearing-range: poses are ``Pose2``
with heading 0 (the course robot always faces +x), landmarks ``Point2``. A state vector is
always the course's ``(n_cols,)`` in native column order; headings never appear in it.
"""

from __future__ import annotations

import gtsam
import numpy as np

from native.schema import Dataset

from .keys import landmark_key


def values_from_state(dataset: Dataset, x: np.ndarray) -> gtsam.Values:
    """`gtsam.Values` holding state ``x`` (headings 0 for bearing-range poses).

    Parameters
    ----------
    dataset : Dataset
    x : ndarray, shape (n_cols,)
        State in native column order [m].
    """
    trajectory, landmarks = dataset.layout.split(_checked_state(dataset, x))
    values = gtsam.Values()
    if dataset.model == "bearing_range":
        for i, (px, py) in enumerate(trajectory.tolist()):
            values.insert(i, gtsam.Pose2(px, py, 0.0))
    else:
        for i, p in enumerate(trajectory):
            values.insert(i, p)
    offset = int(landmark_key(0, dataset.n_poses))
    for j, p in enumerate(landmarks):
        values.insert(offset + j, p)
    return values


def state_from_values(dataset: Dataset, values: gtsam.Values) -> np.ndarray:
    """The (x, y) state in native column order, shape (n_cols,); headings are dropped.

    Uses ``gtsam.utilities.extractPoint2``/``extractPose2`` (C++ loops over the sorted
    `Values`, hence in key = native order); their row counts are checked.
    """
    if dataset.model == "bearing_range":
        poses = gtsam.utilities.extractPose2(values)
        points = gtsam.utilities.extractPoint2(values)
        check_rows("Pose2", poses, dataset.n_poses)
        check_rows("Point2", points, dataset.n_landmarks)
        return dataset.layout.join(poses[:, :2], points)
    points = gtsam.utilities.extractPoint2(values)
    check_rows("Point2", points, dataset.n_poses + dataset.n_landmarks)
    return np.ascontiguousarray(points, dtype=float).reshape(-1)


def headings(dataset: Dataset, values: gtsam.Values) -> np.ndarray:
    """Pose headings θ [rad], shape (n_poses,); zeros for the linear model."""
    if dataset.model != "bearing_range":
        return np.zeros(dataset.n_poses)
    poses = gtsam.utilities.extractPose2(values)
    check_rows("Pose2", poses, dataset.n_poses)
    return np.array(poses[:, 2], dtype=float)


def _checked_state(dataset: Dataset, x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=float).reshape(-1)
    if x.shape != (dataset.n_cols,):
        raise ValueError(
            f"state has {x.size} entries, {dataset.name} needs n_cols = {dataset.n_cols}"
        )
    if not np.all(np.isfinite(x)):
        bad = int(np.flatnonzero(~np.isfinite(x))[0])
        raise ValueError(f"state has a non-finite entry at index {bad}")
    return x


def check_rows(kind: str, array: np.ndarray, expected: int) -> None:
    """Raise when GTSAM returned another number of ``kind`` rows than the graph has."""
    if array.shape[0] != expected:
        raise ValueError(f"Values hold {array.shape[0]} {kind} variables, expected {expected}")
