"""The bearing-range landmark model of a robot that always faces +x.

Measurement function and its Jacobian w.r.t. ``(rx, ry, lx, ly)``, vectorized over
observations::

    d = l - r,   q = dx^2 + dy^2,   rho = sqrt(q)

    h(r, l) = [ atan2(dy, dx) ]        bearing [rad], in [-pi, pi]
              [ rho           ]        range   [m]

    bearing_range_D_pose_landmark = [  dy/q   -dx/q   -dy/q    dx/q  ]
                                    [ -dx/rho -dy/rho  dx/rho  dy/rho ]

The bearing residual is always wrapped, ``wrap_angle(z_bearing - h_bearing)``: the course
file stores measured bearings below ``-pi``, and an unwrapped residual then reads a small
angular error as one of almost ``2 pi``.

Zero range: when a landmark estimate coincides with its robot (``rho < MIN_RANGE``) the
bearing and both Jacobian rows are undefined. Both functions then raise `ZeroRangeError`
(a `ValueError`) naming the first such observation; they never return NaN or Inf.

Reference: CMU 16-833 "Linear and Nonlinear SLAM Solvers", section 2 (nonlinear SLAM).
"""

from __future__ import annotations

import numpy as np

MIN_RANGE = 1e-9
"""Smallest robot-landmark distance [m] at which the model is evaluated. Coordinates of
~10 m carry ~1e-15 m of rounding error, so below a nanometre the bearing is decided by
rounding (errors above 1e-6 rad) and the Jacobian's ``1/q`` exceeds 1e18."""


class ZeroRangeError(ValueError):
    """A landmark estimate (numerically) on top of its robot: bearing undefined."""

    def __init__(self, message: str, row: int, distance: float) -> None:
        super().__init__(message)
        self.row = row
        """Index of the first offending row in the arrays passed (observation index)."""
        self.distance = distance
        """Its robot-landmark distance [m]."""


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap angles to ``[-pi, pi)``.

    Parameters
    ----------
    angle : array_like
        Angles [rad], any shape.

    Returns
    -------
    ndarray, shape of ``angle``
        ``angle - 2 pi k`` for the integer ``k`` that lands it in ``[-pi, pi)`` (a new array).
        The same convention as the course's ``warp2pi``; the final clamp guards the
        half-open bound against rounding.
    """
    angle = np.asarray(angle, dtype=float)
    wrapped = angle - 2.0 * np.pi * np.floor((angle + np.pi) / (2.0 * np.pi))
    wrapped = np.where(wrapped >= np.pi, wrapped - 2.0 * np.pi, wrapped)
    return np.where(wrapped < -np.pi, wrapped + 2.0 * np.pi, wrapped)


def _deltas(robot: np.ndarray, landmark: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(l - r (n, 2), squared distance (n,))``, raising `ZeroRangeError` for coincident points."""
    delta = np.asarray(landmark, dtype=float) - np.asarray(robot, dtype=float)
    if delta.ndim != 2 or delta.shape[1] != 2:
        raise ValueError(f"robot and landmark must have shape (n, 2), got {delta.shape}")
    q = np.einsum("ni,ni->n", delta, delta)
    short = ~(q >= MIN_RANGE**2)  # also catches NaN
    if short.any():
        row = int(np.flatnonzero(short)[0])
        distance = float(np.sqrt(q[row]))
        raise ZeroRangeError(
            f"observation {row} (of {len(q)}): robot and landmark estimate are {distance:.3g} m "
            f"apart (< {MIN_RANGE:g} m); bearing and Jacobian are undefined",
            row,
            distance,
        )
    return delta, q


def bearing_range(robot: np.ndarray, landmark: np.ndarray) -> np.ndarray:
    """Predicted bearing and range of each landmark from its robot.

    Parameters
    ----------
    robot : ndarray, shape (n, 2)
        Robot positions [m].
    landmark : ndarray, shape (n, 2)
        Landmark positions [m].

    Returns
    -------
    ndarray, shape (n, 2)
        ``(bearing [rad] in [-pi, pi] (numpy's atan2), range [m])`` per row.

    Raises
    ------
    ZeroRangeError
        If some pair is closer than `MIN_RANGE`.
    """
    delta, q = _deltas(robot, landmark)
    return np.column_stack([np.arctan2(delta[:, 1], delta[:, 0]), np.sqrt(q)])


def bearing_range_D_pose_landmark(robot: np.ndarray, landmark: np.ndarray) -> np.ndarray:
    """Jacobian of `bearing_range` w.r.t. ``(rx, ry, lx, ly)``, one 2x4 block per row.

    Parameters
    ----------
    robot : ndarray, shape (n, 2)
        Robot positions [m].
    landmark : ndarray, shape (n, 2)
        Landmark positions [m].

    Returns
    -------
    ndarray, shape (n, 2, 4)
        Row 0: bearing [rad/m]; row 1: range [m/m]. Columns 0:2 act on the robot, 2:4 on the
        landmark (see the module docstring for the formula).

    Raises
    ------
    ZeroRangeError
        If some pair is closer than `MIN_RANGE`.
    """
    delta, q = _deltas(robot, landmark)
    rho = np.sqrt(q)
    d_bearing_d_l = np.column_stack([-delta[:, 1] / q, delta[:, 0] / q])  # (n, 2)
    d_range_d_l = delta / rho[:, None]  # (n, 2)
    d_l = np.stack([d_bearing_d_l, d_range_d_l], axis=1)  # (n, 2, 2)
    return np.concatenate([-d_l, d_l], axis=2)


def bearing_range_with_jacobian(
    robot: np.ndarray, landmark: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """`bearing_range` and `bearing_range_D_pose_landmark` from one pass over the pairs.

    Parameters
    ----------
    robot, landmark : ndarray, shape (n, 2)
        Robot and landmark positions [m].

    Returns
    -------
    h : ndarray, shape (n, 2)
        As `bearing_range`.
    H : ndarray, shape (n, 2, 4)
        As `bearing_range_D_pose_landmark` (the same numbers).

    Raises
    ------
    ZeroRangeError
        If some pair is closer than `MIN_RANGE`.
    """
    delta, q = _deltas(robot, landmark)
    dx, dy = delta[:, 0], delta[:, 1]
    rho = np.sqrt(q)
    h = np.empty((q.size, 2))
    h[:, 0] = np.arctan2(dy, dx)
    h[:, 1] = rho
    H = np.empty((2, 4, q.size))  # entry (i, j) of every block contiguous; (n, 2, 4) view
    np.divide(-dy, q, out=H[0, 2])
    np.divide(dx, q, out=H[0, 3])
    np.divide(dx, rho, out=H[1, 2])
    np.divide(dy, rho, out=H[1, 3])
    np.negative(H[:, 2:], out=H[:, :2])
    return h, H.transpose(2, 0, 1)


def bearing_range_residual(measured: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """Residual ``z - h`` with the bearing component wrapped to ``[-pi, pi)``.

    Parameters
    ----------
    measured : ndarray, shape (n, 2)
        Measured ``(bearing [rad], range [m])``; bearings need not be wrapped.
    predicted : ndarray, shape (n, 2)
        Predicted ``(bearing, range)`` from `bearing_range`.

    Returns
    -------
    ndarray, shape (n, 2)
        ``(wrap_angle(z_b - h_b) [rad], z_r - h_r [m])`` (a new array).
    """
    diff = np.subtract(measured, predicted, dtype=float)
    diff[:, 0] = wrap_angle(diff[:, 0])
    return diff
