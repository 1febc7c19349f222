"""SE(2): planar poses ``(x, y, theta)``, vectorized over a leading axis.

Conventions are GTSAM's ``Pose2`` (gtsam/geometry/Pose2.cpp), as the ``gtsam`` wheel is built
(its ``localCoordinates`` is the true ``Logmap`` and its ``retract`` the true ``Expmap``)::

    compose(a, b)   = a * b = (t_a + R_a t_b, theta_a + theta_b)
    inverse(a)      = (-R_a^T t_a, -theta_a)
    between(a, b)   = a^{-1} * b
    expmap(v, w)    = (V(w) v, w),      V(w) = [[s/w, -(1-c)/w], [(1-c)/w, s/w]]
    logmap(t, th)   = (V(th)^{-1} t, th),   th wrapped to [-pi, pi)
    retract(p, d)   = p * expmap(d)     (right perturbation: d's translation in p's frame)
    local(p, q)     = logmap(p^{-1} q)

``J_r(xi)`` is the right Jacobian, ``expmap(xi + d) ~= expmap(xi) * expmap(J_r(xi) d)``;
``J_r^{-1}(logmap(P))`` is the derivative of ``logmap(P * expmap(d))`` at ``d = 0`` (GTSAM's
``LogmapDerivative``). Every angle this module returns is wrapped to [-pi, pi).

Reference: GTSAM ``Pose2::Expmap``, ``Pose2::Logmap``, ``Pose2::AdjointMap``; J. Sola et
al., "A micro Lie theory for state estimation in robotics" (2018), eqs. (156)-(163).
"""

from __future__ import annotations

import numpy as np

TINY_ANGLE = 1e-8
"""Below this |angle| [rad] ``sin(w)/w``, ``(1-cos w)/w`` and ``(1-cos w)/w^2`` are taken from
their two-term series (exact in double precision there); above, ``1 - cos w`` is computed as
``2 sin^2(w/2)``, which does not cancel."""

SMALL_ANGLE = 1e-2
"""Below this |angle| ``(w - sin w)/w^2`` is taken from its series (to w^5; truncation
< 3e-20): the closed form cancels, losing ``eps / w`` absolute."""


def wrap_angle(theta: np.ndarray) -> np.ndarray:
    """``theta`` mapped to [-pi, pi) [rad]; same shape. Angles already in range are
    returned unchanged (``(theta + pi) % 2 pi - pi`` would round them to ~4e-16 absolute)."""
    theta = np.asarray(theta, dtype=float)
    inside = (theta >= -np.pi) & (theta < np.pi)
    return np.where(inside, theta, (theta + np.pi) % (2.0 * np.pi) - np.pi)


def rotation(theta: np.ndarray) -> np.ndarray:
    """Rotation matrices ``R(theta)``, shape ``theta.shape + (2, 2)``."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def _rotate(theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R(theta) v`` for ``v (..., 2)``."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


def _unrotate(theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R(theta)^T v`` for ``v (..., 2)``."""
    return _rotate(-np.asarray(theta), v)


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a * b``; ``a, b`` shape (..., 3), broadcast."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    t = a[..., :2] + _rotate(a[..., 2], b[..., :2])
    return np.concatenate([t, wrap_angle(a[..., 2] + b[..., 2])[..., None]], -1)


def inverse(a: np.ndarray) -> np.ndarray:
    """``a^{-1}``; shape (..., 3)."""
    a = np.asarray(a, dtype=float)
    t = -_unrotate(a[..., 2], a[..., :2])
    return np.concatenate([t, wrap_angle(-a[..., 2])[..., None]], -1)


def between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a^{-1} * b``: pose b in the frame of pose a; shape (..., 3)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    t = _unrotate(a[..., 2], b[..., :2] - a[..., :2])
    return np.concatenate([t, wrap_angle(b[..., 2] - a[..., 2])[..., None]], -1)


def transform_to(pose: np.ndarray, point: np.ndarray) -> np.ndarray:
    """``point`` (..., 2) in the frame of ``pose`` (..., 3): ``R^T (point - t)`` [m]."""
    pose, point = np.asarray(pose, dtype=float), np.asarray(point, dtype=float)
    return _unrotate(pose[..., 2], point - pose[..., :2])


def transform_from(pose: np.ndarray, point: np.ndarray) -> np.ndarray:
    """``point`` (..., 2) given in the frame of ``pose`` (..., 3), in the world: ``t + R p``."""
    pose, point = np.asarray(pose, dtype=float), np.asarray(point, dtype=float)
    return pose[..., :2] + _rotate(pose[..., 2], point)


def _ratios(w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``sin(w)/w``, ``(1-cos w)/w``, ``(1-cos w)/w^2``, ``(w-sin w)/w^2``, without cancellation."""
    w = np.asarray(w, dtype=float)
    w2 = w * w
    tiny = np.abs(w) < TINY_ANGLE
    ws = np.where(tiny, 1.0, w)
    half = np.sin(0.5 * ws)
    one_minus_cos = 2.0 * half * half
    sin_w = np.where(tiny, 1.0 - w2 / 6.0, np.sin(ws) / ws)
    one_minus_cos_w = np.where(tiny, 0.5 * w, one_minus_cos / ws)
    one_minus_cos_w2 = np.where(tiny, 0.5 - w2 / 24.0, one_minus_cos / (ws * ws))
    small = np.abs(w) < SMALL_ANGLE
    wm = np.where(small, 1.0, w)
    series = w / 6.0 - w * w2 / 120.0 + w * w2 * w2 / 5040.0
    w_minus_sin_w2 = np.where(small, series, (wm - np.sin(wm)) / (wm * wm))
    return sin_w, one_minus_cos_w, one_minus_cos_w2, w_minus_sin_w2


def expmap(xi: np.ndarray) -> np.ndarray:
    """``Expmap(xi)`` for tangent vectors ``xi = (v_x, v_y, w)`` (..., 3)."""
    xi = np.asarray(xi, dtype=float)
    a, b, _, _ = _ratios(xi[..., 2])
    v = xi[..., :2]
    t = np.stack([a * v[..., 0] - b * v[..., 1], b * v[..., 0] + a * v[..., 1]], -1)
    return np.concatenate([t, wrap_angle(xi[..., 2])[..., None]], -1)


def logmap(p: np.ndarray) -> np.ndarray:
    """``Logmap(p)`` (..., 3): the tangent vector with ``expmap(logmap(p)) = p``, angle wrapped."""
    p = np.asarray(p, dtype=float)
    w = wrap_angle(p[..., 2])
    a, b, _, _ = _ratios(w)
    det = a * a + b * b
    t = p[..., :2]
    v = np.stack([a * t[..., 0] + b * t[..., 1], -b * t[..., 0] + a * t[..., 1]], -1)
    return np.concatenate([v / det[..., None], w[..., None]], -1)


def retract(p: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """``p * expmap(delta)``; shapes (..., 3)."""
    return compose(p, expmap(delta))


def local(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``logmap(p^{-1} q)``, the inverse of `retract`; shapes (..., 3)."""
    return logmap(between(p, q))


def adjoint(p: np.ndarray) -> np.ndarray:
    """Adjoint matrices ``Ad(p)`` (..., 3, 3): ``p * expmap(d) = expmap(Ad(p) d) * p``.

    ``Ad = [[R, [y, -x]^T], [0, 0, 1]]`` (GTSAM ``Pose2::AdjointMap``).
    """
    p = np.asarray(p, dtype=float)
    out = np.zeros((*p.shape[:-1], 3, 3))
    out[..., :2, :2] = rotation(p[..., 2])
    out[..., 0, 2] = p[..., 1]
    out[..., 1, 2] = -p[..., 0]
    out[..., 2, 2] = 1.0
    return out


def right_jacobian(xi: np.ndarray) -> np.ndarray:
    """Right Jacobian ``J_r(xi)`` (..., 3, 3) of `expmap` (GTSAM's ``ExpmapDerivative``)."""
    xi = np.asarray(xi, dtype=float)
    a, b, c2, d2 = _ratios(xi[..., 2])
    r1, r2 = xi[..., 0], xi[..., 1]
    out = np.zeros((*xi.shape[:-1], 3, 3))
    out[..., 0, 0] = a
    out[..., 0, 1] = b
    out[..., 1, 0] = -b
    out[..., 1, 1] = a
    out[..., 0, 2] = r1 * d2 - r2 * c2
    out[..., 1, 2] = r1 * c2 + r2 * d2
    out[..., 2, 2] = 1.0
    return out


def right_jacobian_inverse(xi: np.ndarray) -> np.ndarray:
    """``J_r(xi)^{-1}`` (..., 3, 3), closed form of the block-triangular inverse.

    ``J_r = [[A, u], [0, 1]]`` with ``A = [[a, b], [-b, a]]``, so ``J_r^{-1} = [[A^{-1},
    -A^{-1} u], [0, 1]]`` and ``A^{-1} = [[a, -b], [b, a]] / (a^2 + b^2)``.
    """
    J = right_jacobian(xi)
    a, b = J[..., 0, 0], J[..., 0, 1]
    det = a * a + b * b
    out = np.zeros_like(J)
    out[..., 0, 0] = a / det
    out[..., 0, 1] = -b / det
    out[..., 1, 0] = b / det
    out[..., 1, 1] = a / det
    u = J[..., :2, 2]
    out[..., :2, 2] = -np.einsum("...ij,...j->...i", out[..., :2, :2], u)
    out[..., 2, 2] = 1.0
    return out
