"""The figures at an estimate, and the decrement that rounding it to a file's digits explains.

The decrement ``λ``, the resolution ``tau`` and the exact system ``A, b`` at the estimate
are the agreement rule's (`compare.checks.optimality`); this module adds what ``verify``
needs besides: the gradient for the report, and the *file-rounding term* ``rho``.

A file that holds few digits holds ``x = x* + u`` with ``|u_j| <= q_j`` componentwise, ``q_j``
half a unit in the last written place of coordinate ``j`` (`native.io.estimates.rounding_bound`:
x, y, θ of each pose, x, y of each landmark). To first order in ``u``, and in the
Gauss-Newton model the decrement itself is defined in::

    r(x* + u)  = r* + A_c u                A_c = A C: the Jacobian in the file's coordinates
    λ(x* + u)  = ||P (r* + A_c u)||        P = A (AᵀA)⁻¹ Aᵀ, the projection onto range(A)
               = ||A_c u||                 P r* = 0 at the optimum (Aᵀ r* = 0), P A_c = A_c
    ||A_c u|| <= || |A_c| |u| || <= || |A_c| q || = rho       componentwise: for each row,
                                           |sum_j a_ij u_j| <= sum_j |a_ij| q_j; the norm
                                           is monotone in each |component|

so ``rho`` bounds, in the worst case over every rounding the digits allow (no expectation,
no factor), the decrement and the separation ``||A (x - x*)||`` of a rounded optimum [σ].
``C`` maps the file's coordinates to the tangent of `compare.problem` (``Log(x⁻¹ x')`` for
SE(2) poses, ``x' - x`` for positions and landmarks)::

    pose k       d tangent_k = [R(θ_k)ᵀ  0; 0  1] d (x_k, y_k, θ_k)       (first order)
    position,    d tangent = d (x, y)
    landmark

The neglected term is the curvature ``sum_i r_i ∇² r_i u`` of the residual, the term
Gauss-Newton itself neglects. For a pose graph verified with pose 0 fixed at the estimate's
own pose 0 (``A`` without pose 0's columns), ``u`` holds pose 0's rounding too: the
measurement residuals depend on every variable, so ``A_c`` here is the measurement rows with
every variable's columns. Its range is the fixed system's (a rigid motion of the whole map
leaves every residual unchanged, so pose 0's columns are combinations of the others'), hence
``P A_c = A_c`` still.

Reference: Higham, "Accuracy and Stability of Numerical Algorithms" (2nd ed., 2002), §7.2
(componentwise perturbation bounds ``|δ(Ax)| <= |A| |δx|``); Nocedal & Wright, "Numerical
Optimization" (2nd ed.), §10.3 (the Gauss-Newton model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse

from compare.checks.optimality import Linearized


@dataclass(frozen=True)
class FirstOrder:
    """The figures at one estimate in the exact cost (`compare.checks.optimality`)."""

    chi2: float
    """``||b||²`` at the estimate (pose graphs: the measurement factors only)."""
    gradient_norm: float
    """``||2 Aᵀb||`` (per unit of the tangent coordinates: 1/m, 1/rad)."""
    decrement: float
    """``λ`` [σ]: one more exact Gauss-Newton step's length in the whitened metric; NaN when
    the system cannot be factorized (then `note` says so)."""
    resolution: float
    """``tau`` [σ]: the smallest decrement the arithmetic resolves at the estimate."""
    note: str | None = None
    """Why the decrement is missing, if it is."""

    @property
    def predicted_decrease(self) -> float:
        """``λ²``: the chi2 decrease one more exact Gauss-Newton step predicts."""
        return self.decrement**2


def first_order(lin: Linearized) -> FirstOrder:
    """`FirstOrder` of an estimate from its exact system (no further factorization)."""
    opt = lin.optimality
    note = None
    if math.isnan(opt.decrement):
        note = (
            "no Gauss-Newton step at the estimate (its AᵀA is not positive definite "
            "in double precision, or a value is not finite)"
        )
    gradient = (
        2.0 * float(np.linalg.norm(lin.A.T @ lin.b)) if np.all(np.isfinite(lin.b)) else math.nan
    )
    return FirstOrder(opt.chi2, gradient, opt.decrement, opt.resolution, note)


def tangent_D_coordinates(poses: np.ndarray, n_landmarks: int) -> scipy.sparse.csr_array:
    """``C`` (N, N) of the module docstring: tangent steps per unit of the file's coordinates.

    Parameters
    ----------
    poses : ndarray, shape (n, 3) or (n, 2)
        SE(2) poses ``(x, y, θ)`` [m, m, rad] (blocks ``R(θ)ᵀ`` and 1), or the course's
        positions (identity).
    n_landmarks : int
        Landmarks after the poses (identity).

    Returns
    -------
    scipy.sparse.csr_array, shape (N, N)
        ``N = poses.size + 2 n_landmarks``, columns in `compare.problem` order.
    """
    n, width = poses.shape
    size = poses.size + 2 * n_landmarks
    if width == 2:
        return scipy.sparse.csr_array(scipy.sparse.identity(size, format="csr"))
    assert width == 3, poses.shape
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    base = 3 * np.arange(n)
    # R(θ)ᵀ = [[c, s], [-s, c]] on (x, y); 1 on θ
    rows = [base, base, base + 1, base + 1, base + 2]
    cols = [base, base + 1, base, base + 1, base + 2]
    vals = [c, s, -s, c, np.ones(n)]
    lm = poses.size + np.arange(2 * n_landmarks)
    coo = scipy.sparse.coo_array(
        (
            np.concatenate([*vals, np.ones(lm.size)]),
            (np.concatenate([*rows, lm]), np.concatenate([*cols, lm])),
        ),
        shape=(size, size),
    )
    return coo.tocsr()


def file_rounding(A: scipy.sparse.sparray, C: scipy.sparse.sparray, q: np.ndarray) -> float:
    """``rho = || |A C| q ||`` [σ] (module docstring): the worst decrement (and separation
    from the optimum) that rounding each file coordinate by at most ``q (N,)`` produces.

    ``A`` (m, N) is the exact whitened Jacobian with every variable's columns, ``C`` (N, N)
    `tangent_D_coordinates`; NaN when ``A`` or ``q`` is not finite.
    """
    q = np.asarray(q, dtype=float)
    assert A.shape[1] == C.shape[0] == C.shape[1] == q.shape[0], (A.shape, C.shape, q.shape)
    rows = abs(scipy.sparse.csr_array(A @ C)) @ q
    return float(np.linalg.norm(rows))
