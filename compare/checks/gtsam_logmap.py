"""The rounding of GTSAM 4.3's ``Pose2::LogmapDerivative`` closed form, derived from the
formula (`native.pose_graph.factors.gtsam_logmap_derivative`), per relative-pose factor.

For a residual ``e = (v1, v2, a)`` with ``|a| > 1e-5`` GTSAM evaluates::

    h   = sin(a) / (2 (1 - cos a))                   (cot(a/2) / 2)
    M00 = M11 = a h        M01 = -a/2   M10 = a/2    M22 = 1
    M02 = v1/a - v1 h + v2/2      M12 = v2/a - v1/2 - v2 h

``cos a`` is within one ulp (``<= 2u``) and ``1 - cos a`` is exact (Sterbenz), so it
carries a relative error ``2u / (1 - cos a) ~ 4u / a²``; ``h`` adds three roundings::

    eps_h = 2u / (1 - cos a) + 3u
    |δM00| <= |a h| (eps_h + u)
    |δM02| <= u |v1/a| + (eps_h + u) |v1 h| + gamma_2 (|v1/a| + |v1 h| + |v2/2|)

(``M12`` alike): an error ``~ 4u |v| / a³`` against an entry ``~ v a / 12`` — the
cancellation of ``v/a - v h``. Below ``1e-5`` the formula is its truncated series (``M = I``
but for ``M02 = v2/2``, ``M12 = -v1/2``): exact operations, no such term. Where ``|a|`` is
within its own rounding of the switch, a side may take either branch: the bound adds the
difference of the two branches there.

The residual's Jacobian is ``J = M D`` with ``D = [-Ad(hx⁻¹), I]`` (GTSAM's
``Pose2::between`` derivatives, ``hx = p_i⁻¹ p_j``), whitened by any ``W`` with
``WᵀW = Ω``, whose columns have length ``sqrt(Ω_jj)``: so every whitened entry in column
``c`` errs by at most ``sum_j sqrt(Ω_jj) (|δM| |D|)_jc``.

GTSAM's residual itself (``Pose2::Logmap``: ``v = a / ((c-1)² + s²) · R_π/2 (Rᵀt - t)``)
cancels too: ``c - 1`` of a composed rotation carries ``c``'s rounding (~2 ulp of 1) where
the true value is ``-a²/2``, and ``Rᵀt - t ~ a t``, so each component of ``v`` errs by up to
``2 COS_ULP ||t|| / |a|``; below ``|a| = 1e-10`` GTSAM takes ``v = t``, off by up to
``|a| ||t|| / 2``. That error enters the whitened ``b`` and, through ``v``, ``M02`` and ``M12``.
"""

from __future__ import annotations

import numpy as np

from native.pose_graph import se2
from native.pose_graph.factors import GTSAM_LOGMAP_SMALL

from .optimality import GAMMA, UNIT_ROUNDOFF

COS_ULP = 2.0 * UNIT_ROUNDOFF
"""One ulp of a value in (0.5, 1], the bound on libm's ``cos`` there (relative 2u)."""


LOGMAP_SMALL = 1e-10
"""GTSAM's switch to ``v = t`` in ``Pose2::Logmap`` [rad]."""


def residual_rounding(e: np.ndarray) -> np.ndarray:
    """``|δe| (k, 3)``: the bound on the error of GTSAM's ``Logmap`` residual at ``e (k, 3)``
    (module docstring; the rotation error's own rounding is the exact rule's)."""
    e = np.asarray(e, dtype=float)
    t = np.hypot(e[:, 0], e[:, 1])
    a = np.abs(e[:, 2])
    with np.errstate(divide="ignore", invalid="ignore"):
        closed = np.where(t == 0.0, 0.0, 2.0 * COS_ULP * t / a)
    dv = np.where(a < LOGMAP_SMALL, 0.5 * a * t, closed)
    out = np.zeros_like(e)
    out[:, 0] = out[:, 1] = dv
    return out


def derivative_rounding(e: np.ndarray, angle_rounding: np.ndarray) -> np.ndarray:
    """``|δM| (k, 3, 3)``: the bound on the rounding of GTSAM's ``LogmapDerivative`` at
    residuals ``e (k, 3)`` [m, m, rad] (module docstring); ``angle_rounding (k,)`` [rad]
    bounds the rounding of each ``a``, for the branch either side may take."""
    u = UNIT_ROUNDOFF
    e = np.asarray(e, dtype=float)
    v1, v2, alpha = e[:, 0], e[:, 1], e[:, 2]
    straddle = np.abs(np.abs(alpha) - GTSAM_LOGMAP_SMALL) <= angle_rounding
    big = (np.abs(alpha) > GTSAM_LOGMAP_SMALL) | straddle  # a side may take the closed form
    a = np.where(big, alpha, 1.0)
    one_minus_cos = 1.0 - np.cos(a)
    h = 0.5 * np.sin(a) / one_minus_cos
    eps_h = COS_ULP / one_minus_cos + 3.0 * u
    g2 = 2.0 * u / (1.0 - 2.0 * u)
    out = np.zeros((e.shape[0], 3, 3))
    diag = np.abs(a * h) * (eps_h + u)
    out[:, 0, 0] = out[:, 1, 1] = np.where(big, diag, 0.0)
    for row, (v, w) in enumerate(((v1, v2), (v2, v1))):
        t1, t2, t3 = np.abs(v / a), np.abs(v * h), np.abs(0.5 * w)
        out[:, row, 2] = np.where(big, u * t1 + (eps_h + u) * t2 + g2 * (t1 + t2 + t3), 0.0)
    dv = residual_rounding(e)[:, 0]  # through v: |1/a - h| ~ |a|/12 (closed), 1/2 (both)
    slope = np.where(big, np.abs(1.0 / a - h), 0.0)
    out[:, 0, 2] += slope * dv + 0.5 * dv
    out[:, 1, 2] += slope * dv + 0.5 * dv
    if straddle.any():
        out[straddle] += _branch_difference(v1[straddle], v2[straddle], a[straddle], h[straddle])
    return out


def _branch_difference(v1: np.ndarray, v2: np.ndarray, a: np.ndarray, h: np.ndarray) -> np.ndarray:
    """``|M_closed(e) - M_series(e)| (k, 3, 3)`` at residuals near the switch."""
    out = np.zeros((a.size, 3, 3))
    out[:, 0, 0] = out[:, 1, 1] = np.abs(a * h - 1.0)
    out[:, 0, 1] = out[:, 1, 0] = np.abs(0.5 * a)
    out[:, 0, 2] = np.abs(v1 / a - v1 * h)
    out[:, 1, 2] = np.abs(v2 / a - v2 * h)
    return out


def jacobian_rounding(
    e: np.ndarray, hx: np.ndarray, information: np.ndarray, angle_rounding: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The bounds (k, 3, 6) and (k, 3) on each whitened Jacobian and residual entry's error
    from GTSAM's ``LogmapDerivative`` and ``Logmap`` at residuals ``e (k, 3)``, relative
    poses ``hx = p_i⁻¹ p_j (k, 3)`` and informations ``(k, 3, 3)``, in the columns
    ``(x_i, y_i, θ_i, x_j, y_j, θ_j)``."""
    dM = derivative_rounding(e, angle_rounding)
    c, s = np.abs(np.cos(hx[:, 2])), np.abs(np.sin(hx[:, 2]))
    t = se2.inverse(hx)[:, :2]  # the translation of hx⁻¹: Ad(hx⁻¹)'s last column
    D = np.zeros((hx.shape[0], 3, 6))
    D[:, 0, 0], D[:, 0, 1], D[:, 0, 2] = c, s, np.abs(t[:, 1])
    D[:, 1, 0], D[:, 1, 1], D[:, 1, 2] = s, c, np.abs(t[:, 0])
    D[:, 2, 2] = 1.0
    D[:, :, 3:] = np.eye(3)
    dJ = np.einsum("kij,kjc->kic", dM, D)
    col = np.sqrt(np.abs(np.diagonal(information, axis1=1, axis2=2)))  # (k, 3)
    per_column = np.einsum("kj,kjc->kc", col, dJ)
    per_row = np.einsum("kj,kj->k", col, residual_rounding(e))
    dA = np.broadcast_to(per_column[:, None, :], dJ.shape).copy()
    return dA, np.broadcast_to(per_row[:, None], e.shape).copy()


def angle_rounding(theta_i: np.ndarray, theta_j: np.ndarray, z_theta: np.ndarray) -> np.ndarray:
    """Bound (k,) [rad] on the rounding of a relative pose's rotation error
    ``wrap(θ_j - θ_i - z_θ)`` on either side (operands and the 2π of the wrap)."""
    return GAMMA * (np.abs(theta_i) + np.abs(theta_j) + np.abs(z_theta) + 2.0 * np.pi)
