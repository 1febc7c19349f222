"""Residuals and analytic Jacobians of the planar factors, exactly as GTSAM defines them.

Every function is vectorized over ``k`` measurements and returns the unwhitened residual
``e (k, d)`` and its Jacobians with respect to the right perturbations of the variables
(`native.pose_graph.se2`: ``pose * expmap(d)``, ``landmark + d``), ``e(x (+) d) ~= e(x) + J d``::

    relative pose (BetweenFactorPose2)   e = logmap(z^{-1} * (p_i^{-1} p_j))       d = 3
        e_D_pose_j = J_r^{-1}(e),   e_D_pose_i = -J_r^{-1}(e) Ad((p_i^{-1} p_j)^{-1})
    relative pose, g2o convention        e = toVector(z^{-1} * (p_i^{-1} p_j))     d = 3
        (x, y, wrapped theta) of the error pose, not its logmap (g2o's EdgeSE2)
    landmark in robot frame              e = R_i^T (l - t_i) - z   (pose.transformTo(l))
    bearing-range (BearingRangeFactor2D) e = (wrap(bearing - z_b), range - z_r)
        bearing = atan2(d_y, d_x), range = |d|, d = R_i^T (l - t_i)

The residual sign is GTSAM's, ``h(x) (-) z``; whitened with ``R^T R = Omega`` it is
``R e``, and ``||R e||^2`` summed is the project's cost (twice GTSAM's error). The wheel's
``BetweenFactorPose2`` uses the exact derivative of its ``Local`` (a test checks GTSAM's
own ``linearize`` against these blocks), so the Jacobians here are exact derivatives.

Reference: GTSAM ``BetweenFactor::evaluateError``, ``Pose2::between``, ``Pose2::bearing``,
``Pose2::range``, ``Pose2::transformTo``; g2o ``EdgeSE2::computeError``.
"""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np

from ..course.bearing_range import ZeroRangeError
from . import se2

Convention = Literal["gtsam", "g2o"]
"""Residual of a relative-pose factor: GTSAM's ``logmap`` of the error pose, or g2o's
``(x, y, theta)`` of it. They agree to first order and have slightly different optima."""

CONVENTIONS: tuple[str, ...] = get_args(Convention)

Derivative = Literal["exact", "gtsam"]
"""How the derivative of GTSAM's ``logmap`` is evaluated: exactly (`native.pose_graph.se2`, no
cancellation), or with GTSAM 4.3's own closed form (``Pose2::LogmapDerivative``), whose
``1/a - cot(a/2)/2`` and ``1 - cos a`` cancel for rotation errors 1e-5 < |a| < 1e-2 (up to
8e-5 absolute at |a| = 2e-5, where the true entry is ~v/12). GTSAM's Gauss-Newton steps use
that formula, so its fixed point sits where *its* Jacobian is orthogonal to the residual:
~1e-6 m from the true optimum on intel. ``gtsam`` reproduces it, to show that this is the
whole difference; ``exact`` is the optimum of the cost itself."""

DERIVATIVES: tuple[str, ...] = get_args(Derivative)

GTSAM_LOGMAP_SMALL = 1e-5
"""GTSAM's switch to its small-angle ``LogmapDerivative`` [rad]."""


def gtsam_logmap_derivative(e: np.ndarray) -> np.ndarray:
    """GTSAM 4.3's ``Pose2::LogmapDerivative`` at tangent vectors ``e (k, 3)``, its
    arithmetic kept (cancellation included); (k, 3, 3)."""
    e = np.asarray(e, dtype=float)
    alpha, v1, v2 = e[:, 2], e[:, 0], e[:, 1]
    big = np.abs(alpha) > GTSAM_LOGMAP_SMALL
    a = np.where(big, alpha, 1.0)
    alpha_inv = 1.0 / a
    half_cot = 0.5 * np.sin(a) / (1.0 - np.cos(a))
    out = np.zeros((e.shape[0], 3, 3))
    out[:, 0, 0] = np.where(big, a * half_cot, 1.0)
    out[:, 0, 1] = np.where(big, -0.5 * a, 0.0)
    out[:, 0, 2] = np.where(big, v1 * alpha_inv - v1 * half_cot + 0.5 * v2, 0.5 * v2)
    out[:, 1, 0] = np.where(big, 0.5 * a, 0.0)
    out[:, 1, 1] = np.where(big, a * half_cot, 1.0)
    out[:, 1, 2] = np.where(big, v2 * alpha_inv - 0.5 * v1 - v2 * half_cot, -0.5 * v1)
    out[:, 2, 2] = 1.0
    return out


def relative_pose(
    pose_i: np.ndarray,
    pose_j: np.ndarray,
    z: np.ndarray,
    convention: Convention = "gtsam",
    derivative: Derivative = "exact",
    *,
    jacobians: bool = True,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Relative-pose residual and Jacobians.

    Parameters
    ----------
    pose_i, pose_j : ndarray, shape (k, 3)
        Poses ``(x, y, theta)`` [m, m, rad].
    z : ndarray, shape (k, 3)
        Measured pose j in the frame of pose i.
    convention : {'gtsam', 'g2o'}
        Residual convention (module docstring).
    derivative : {'exact', 'gtsam'}
        `Derivative` of GTSAM's logmap (``convention='gtsam'`` only).
    jacobians : bool
        False returns ``(e, None, None)`` (for cost evaluations).

    Returns
    -------
    e : ndarray, shape (k, 3)
    e_D_pose_i, e_D_pose_j : ndarray, shape (k, 3, 3)
    """
    pose_i = np.asarray(pose_i, dtype=float)
    pose_j = np.asarray(pose_j, dtype=float)
    z = np.asarray(z, dtype=float)
    ci, si = np.cos(pose_i[:, 2]), np.sin(pose_i[:, 2])
    cj, sj = np.cos(pose_j[:, 2]), np.sin(pose_j[:, 2])
    trig = (ci, si, cj, sj, np.cos(z[:, 2]), np.sin(z[:, 2]))
    return _relative_pose(pose_i, pose_j, z, trig, convention, derivative, jacobians)


def relative_pose_of(
    poses: np.ndarray,
    i: np.ndarray,
    j: np.ndarray,
    z: np.ndarray,
    z_trig: tuple[np.ndarray, np.ndarray],
    convention: Convention = "gtsam",
    derivative: Derivative = "exact",
    *,
    jacobians: bool = True,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """`relative_pose` of ``poses[i]``, ``poses[j]`` with the trigonometry done once per pose
    (``n_poses`` cosines, not one per factor) and ``z_trig = (cos z_theta, sin z_theta)``
    given (the same at every linearization point: computed once per graph).

    Parameters
    ----------
    poses : ndarray, shape (n_poses, 3)
    i, j : ndarray of int, shape (k,)
        Pose indices of each factor.
    z : ndarray, shape (k, 3)
    z_trig : (ndarray, ndarray), shapes (k,), (k,)
    convention, derivative, jacobians
        As for `relative_pose`.

    Returns
    -------
    As `relative_pose`; equal to it up to rounding (~1e-16).
    """
    theta = poses[:, 2]
    c, s = np.cos(theta), np.sin(theta)
    trig = (c[i], s[i], c[j], s[j], *z_trig)
    return _relative_pose(poses[i], poses[j], z, trig, convention, derivative, jacobians)


_Trig = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""``(cos, sin)`` of the headings of pose i, pose j and the measurement, each (k,)."""


def _relative_pose(
    pose_i: np.ndarray,
    pose_j: np.ndarray,
    z: np.ndarray,
    trig: _Trig,
    convention: Convention,
    derivative: Derivative,
    jacobians: bool,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    if convention not in CONVENTIONS:
        raise ValueError(f"unknown convention {convention!r}; choose one of {CONVENTIONS}")
    hx, ep, ep_cs = _between_and_error_pose(pose_i, pose_j, z, trig)
    # every array is built entry-major ((3, k), (3, 3, k): each entry's k values contiguous)
    # and returned as a (k, ...) view, so that the whitening reads it without a copy
    et, ratios = _residual_entries(ep, convention)
    e = et.T
    if not jacobians:
        return e, None, None
    Mt = _e_D_error(et, ep_cs, ratios, convention, derivative)
    Pt = _e_D_pose_i(Mt, hx)
    return e, Pt.transpose(2, 0, 1), Mt.transpose(2, 0, 1)


_Entries = tuple[np.ndarray, np.ndarray, np.ndarray]
"""``x``, ``y``, ``theta`` of k poses, each (k,)."""

_Rotated = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""``x``, ``y``, ``cos theta``, ``sin theta`` of k poses, each (k,)."""


def _wrap(theta: np.ndarray) -> np.ndarray:
    """`se2.wrap_angle` computing the remainder only where an angle is out of [-pi, pi)."""
    inside = (theta >= -np.pi) & (theta < np.pi)
    if inside.all():
        return theta
    out = theta.copy()
    outside = ~inside
    out[outside] = se2.wrap_angle(theta[outside])
    return out


def _between_and_error_pose(
    pose_i: np.ndarray, pose_j: np.ndarray, z: np.ndarray, trig: _Trig
) -> tuple[_Rotated, _Entries, tuple[np.ndarray, np.ndarray]]:
    """``hx = between(pose_i, pose_j)`` (its heading as cosine and sine) and the error pose
    ``between(z, hx)``, entry by entry, with the cosine and sine of its heading: the same
    arithmetic as `native.pose_graph.se2` without its stacked temporaries, and the angles'
    trigonometry by the sum formulas from the poses' own (no cosine per factor)."""
    ci, si, cj, sj, cz, sz = trig
    dx, dy = pose_j[:, 0] - pose_i[:, 0], pose_j[:, 1] - pose_i[:, 1]
    hx_x, hx_y = ci * dx + si * dy, ci * dy - si * dx
    ch, sh = cj * ci + sj * si, sj * ci - cj * si  # cos, sin of theta_j - theta_i
    ux, uy = hx_x - z[:, 0], hx_y - z[:, 1]
    ep_x, ep_y = cz * ux + sz * uy, cz * uy - sz * ux
    ep_t = _wrap(pose_j[:, 2] - pose_i[:, 2] - z[:, 2])
    ep_cs = (ch * cz + sh * sz, sh * cz - ch * sz)  # cos, sin of ep_t
    return (hx_x, hx_y, ch, sh), (ep_x, ep_y, ep_t), ep_cs


def _residual_entries(
    ep: _Entries, convention: Convention
) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
    """The residual, entry-major (3, k): ``logmap`` of the error pose (GTSAM) or its
    ``(x, y, theta)`` (g2o); and, for GTSAM, ``(a, b, c2, d2, inv_det)`` of `se2._ratios`."""
    ep_x, ep_y, ep_t = ep
    et = np.empty((3, ep_t.shape[0]))
    ratios = None
    if convention == "gtsam":
        a, b, c2, d2 = se2._ratios(ep_t)
        inv_det = 1.0 / (a * a + b * b)
        et[0] = (a * ep_x + b * ep_y) * inv_det
        et[1] = (a * ep_y - b * ep_x) * inv_det
        ratios = (a, b, c2, d2, inv_det)
    else:
        et[0], et[1] = ep_x, ep_y
    et[2] = ep_t
    return et, ratios


def _e_D_error(
    et: np.ndarray,
    ep_cs: tuple[np.ndarray, np.ndarray],
    ratios: tuple[np.ndarray, ...] | None,
    convention: Convention,
    derivative: Derivative,
) -> np.ndarray:
    """Derivative of the residual with respect to the error pose (whose heading has cosine
    and sine ``ep_cs``), entry-major (3, 3, k)."""
    Mt = np.zeros((3, 3, et.shape[1]))
    if convention == "g2o":
        c, s = ep_cs
        Mt[0, 0], Mt[0, 1] = c, -s
        Mt[1, 0], Mt[1, 1] = s, c
    elif derivative == "gtsam":
        Mt = np.ascontiguousarray(gtsam_logmap_derivative(et.T).transpose(1, 2, 0))
    else:  # J_r^{-1}(e), as `native.pose_graph.se2.right_jacobian_inverse`
        assert ratios is not None
        a, b, c2, d2, inv_det = ratios
        u1 = et[0] * d2 - et[1] * c2
        u2 = et[0] * c2 + et[1] * d2
        m00, m01 = a * inv_det, -b * inv_det
        Mt[0, 0], Mt[0, 1] = m00, m01
        Mt[1, 0], Mt[1, 1] = -m01, m00
        Mt[0, 2] = -(m00 * u1 + m01 * u2)
        Mt[1, 2] = -(m00 * u2 - m01 * u1)
    Mt[2, 2] = 1.0
    return Mt


def _e_D_pose_i(Mt: np.ndarray, hx: _Rotated) -> np.ndarray:
    """``e_D_pose_i = -e_D_error Ad(hx^{-1})``, entry-major (3, 3, k), with
    ``Ad(hx^{-1}) = [[ch, sh, iy], [-sh, ch, -ix], [0, 0, 1]]``."""
    hx_x, hx_y, ch, sh = hx
    ix, iy = -(ch * hx_x + sh * hx_y), sh * hx_x - ch * hx_y
    Pt = np.zeros((3, 3, hx_x.shape[0]))
    for r in (0, 1):
        m0, m1, m2 = Mt[r, 0], Mt[r, 1], Mt[r, 2]
        Pt[r, 0] = m1 * sh - m0 * ch
        Pt[r, 1] = -(m0 * sh + m1 * ch)
        Pt[r, 2] = m1 * ix - m0 * iy - m2
    Pt[2, 2] = -1.0
    return Pt


def landmark_xy(
    pose: np.ndarray, landmark: np.ndarray, z: np.ndarray, *, jacobians: bool = True
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Landmark-in-robot-frame residual ``transformTo(pose, l) - z`` and Jacobians.

    Parameters
    ----------
    pose : ndarray, shape (k, 3)
    landmark : ndarray, shape (k, 2)
        Landmark positions [m].
    z : ndarray, shape (k, 2)
        Measured landmark position in the robot frame [m].
    jacobians : bool
        False returns ``(e, None, None)``.

    Returns
    -------
    e : ndarray, shape (k, 2)
    e_D_pose : ndarray, shape (k, 2, 3)
        ``[-I, (d_y, -d_x)^T]``.
    e_D_landmark : ndarray, shape (k, 2, 2)
        ``R^T``.
    """
    d = se2.transform_to(pose, landmark)
    e = d - np.asarray(z, dtype=float)
    if not jacobians:
        return e, None, None
    k = e.shape[0]
    e_D_pose = np.zeros((k, 2, 3))
    e_D_pose[:, 0, 0] = -1.0
    e_D_pose[:, 1, 1] = -1.0
    e_D_pose[:, 0, 2] = d[:, 1]
    e_D_pose[:, 1, 2] = -d[:, 0]
    e_D_landmark = np.swapaxes(se2.rotation(np.asarray(pose)[:, 2]), -1, -2)
    return e, e_D_pose, e_D_landmark


def bearing_range(
    pose: np.ndarray, landmark: np.ndarray, z: np.ndarray, *, jacobians: bool = True
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Bearing-range residual (bearing relative to the heading, Rot2 chart) and Jacobians.

    Parameters
    ----------
    pose : ndarray, shape (k, 3)
    landmark : ndarray, shape (k, 2)
    z : ndarray, shape (k, 2)
        Measured ``(bearing [rad], range [m])``; bearings need not be wrapped.

    Returns
    -------
    e : ndarray, shape (k, 2)
        ``(wrap(bearing - z_b) [rad], range - z_r [m])``.
    e_D_pose : ndarray, shape (k, 2, 3)
    e_D_landmark : ndarray, shape (k, 2, 2)

    Raises
    ------
    ZeroRangeError
        A landmark at its robot's position (bearing undefined).
    """
    z = np.asarray(z, dtype=float)
    d = se2.transform_to(pose, landmark)
    r2 = np.einsum("ki,ki->k", d, d)
    if np.any(r2 == 0.0):
        k = int(np.flatnonzero(r2 == 0.0)[0])
        raise ZeroRangeError(
            f"bearing-range measurement {k}: landmark at its robot's position", k, 0.0
        )
    r = np.sqrt(r2)
    e = np.column_stack([se2.wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - z[:, 0]), r - z[:, 1]])
    if not jacobians:
        return e, None, None
    k = e.shape[0]
    e_D_d = np.zeros((k, 2, 2))
    e_D_d[:, 0, 0] = -d[:, 1] / r2
    e_D_d[:, 0, 1] = d[:, 0] / r2
    e_D_d[:, 1, 0] = d[:, 0] / r
    e_D_d[:, 1, 1] = d[:, 1] / r
    e_D_pose = np.zeros((k, 2, 3))
    e_D_pose[:, :, :2] = -e_D_d
    e_D_pose[:, 0, 2] = -1.0
    e_D_landmark = e_D_d @ np.swapaxes(se2.rotation(np.asarray(pose)[:, 2]), -1, -2)
    return e, e_D_pose, e_D_landmark


def pose_prior(pose: np.ndarray, prior: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Prior residual ``logmap(prior^{-1} pose)`` (GTSAM's ``PriorFactorPose2``) and its
    Jacobian ``J_r^{-1}(e)``; shapes (3,) and (3, 3)."""
    e = se2.local(prior, pose)
    return e, se2.right_jacobian_inverse(e)
