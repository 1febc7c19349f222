"""The state layout: which columns of ``x`` belong to which pose and landmark.

::

    x = [r0x, r0y, r1x, r1y, ..., l0x, l0y, l1x, l1y, ...]     (n_cols = 2 (n_poses + n_landmarks))

A schema module: both pipelines use it (`slam_gtsam` may import it), it holds no solver math.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StateLayout:
    """Column order of the state vector: all poses first, then all landmarks.

    Nobody else does index arithmetic on ``x``: ask the layout.
    """

    n_poses: int
    """Number of robot positions (each 2 columns)."""
    n_landmarks: int
    """Number of landmark positions (each 2 columns)."""

    @property
    def n_cols(self) -> int:
        """Number of state entries, ``2 (n_poses + n_landmarks)``."""
        return 2 * (self.n_poses + self.n_landmarks)

    @property
    def landmark_offset(self) -> int:
        """Column of landmark 0's x coordinate, ``2 n_poses``."""
        return 2 * self.n_poses

    def pose_slice(self, i: int) -> slice:
        """Columns of pose ``i``."""
        if not 0 <= i < self.n_poses:
            raise IndexError(f"pose {i} out of range [0, {self.n_poses})")
        return slice(2 * i, 2 * i + 2)

    def landmark_slice(self, j: int) -> slice:
        """Columns of landmark ``j``."""
        if not 0 <= j < self.n_landmarks:
            raise IndexError(f"landmark {j} out of range [0, {self.n_landmarks})")
        return slice(self.landmark_offset + 2 * j, self.landmark_offset + 2 * j + 2)

    def pose_columns(self, i: np.ndarray) -> np.ndarray:
        """First (x) column of each pose index in ``i``; shape of ``i``. Vectorized."""
        return 2 * np.asarray(i, dtype=np.int64)

    def landmark_columns(self, j: np.ndarray) -> np.ndarray:
        """First (x) column of each landmark index in ``j``; shape of ``j``. Vectorized."""
        return self.landmark_offset + 2 * np.asarray(j, dtype=np.int64)

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Copies of ``trajectory (n_poses, 2)`` and ``landmarks (n_landmarks, 2)`` from ``x``."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (self.n_cols,):
            raise ValueError(f"state has {x.size} entries, layout expects {self.n_cols}")
        off = self.landmark_offset
        return x[:off].reshape(-1, 2).copy(), x[off:].reshape(-1, 2).copy()

    def join(self, trajectory: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
        """Inverse of `split`: a new state of shape ``(n_cols,)``."""
        trajectory = np.asarray(trajectory, dtype=float)
        landmarks = np.asarray(landmarks, dtype=float)
        if trajectory.shape != (self.n_poses, 2) or landmarks.shape != (self.n_landmarks, 2):
            raise ValueError(
                f"expected trajectory ({self.n_poses}, 2) and landmarks ({self.n_landmarks}, 2), "
                f"got {trajectory.shape} and {landmarks.shape}"
            )
        return np.concatenate([trajectory.reshape(-1), landmarks.reshape(-1)])

    def n_rows(self, n_observations: int) -> int:
        """Rows of the whitened system: prior (2) + odometry 2 (n_poses-1) + 2 n_observations."""
        return 2 * self.n_poses + 2 * n_observations
