"""GTSAM variable keys, and the contract that their sorted order is the native column order.

Integer keys::

    pose_key(i)     = i                   i = 0 .. n_poses - 1
    landmark_key(j) = n_poses + j         j = 0 .. n_landmarks - 1

GTSAM keeps `Values` and key sets sorted by key, so sorted-key order is the native state
order (poses, then landmarks). With ``X(i)``/``L(j)`` symbols it would not be: ``'l' < 'x'``
puts every landmark first. Code that reads Jacobians still passes an explicit
`natural_ordering` rather than relying on a default.
"""

from __future__ import annotations

import gtsam
import numpy as np

from native.schema import StateLayout


def pose_key(i: int | np.ndarray) -> int | np.ndarray:
    """Key of pose ``i`` (int or int array): ``i`` itself."""
    return i if isinstance(i, int) else np.asarray(i, dtype=np.int64)


def landmark_key(j: int | np.ndarray, n_poses: int) -> int | np.ndarray:
    """Key of landmark ``j`` (int or int array): ``n_poses + j``."""
    return n_poses + j if isinstance(j, int) else n_poses + np.asarray(j, dtype=np.int64)


def n_keys(layout: StateLayout) -> int:
    """Number of variables, ``n_poses + n_landmarks``."""
    return layout.n_poses + layout.n_landmarks


def natural_ordering(layout: StateLayout) -> gtsam.Ordering:
    """Explicit `gtsam.Ordering` of all keys in native column order (poses, then landmarks)."""
    return gtsam.Ordering(list(range(n_keys(layout))))


def key_name(key: int, layout: StateLayout, landmark_ids: np.ndarray | None = None) -> str:
    """Human name of a key: ``pose 3``, ``landmark 7`` (with its file index if it differs).

    Parameters
    ----------
    key : int
        A GTSAM key of this layout.
    layout : StateLayout
    landmark_ids : ndarray of int64, shape (n_landmarks,), optional
        `Dataset.landmark_ids`: the source-file index of each landmark.
    """
    key = int(key)
    if 0 <= key < layout.n_poses:
        return f"pose {key}"
    j = key - layout.n_poses
    if 0 <= j < layout.n_landmarks:
        if landmark_ids is not None and int(landmark_ids[j]) != j:
            return f"landmark {j} (file index {int(landmark_ids[j])})"
        return f"landmark {j}"
    return f"key {key} (not a variable of this dataset)"
