"""How many digits a least-squares solve can keep: the condition number of the whitened A.

QR works on ``A`` and loses about ``log10 cond(A)`` of the 16 digits of a double; the
normal-equation solvers (LU, Cholesky, ``spsolve`` on ``AᵀA``) work on
``cond(AᵀA) = cond(A)²`` and lose twice as many. When that leaves fewer than
`NORMAL_EQUATIONS_MIN_DIGITS`, ``slam-xcheck solve`` warns; when a factorization fails on
a valid dataset, the CLI says which family still works (exit code 4).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

DOUBLE_DIGITS = -math.log10(np.finfo(float).eps)
"""Decimal digits of a double, ~15.65."""

NORMAL_EQUATIONS_MIN_DIGITS = 6.0
"""Warn when the normal equations keep fewer digits than this (cond(AᵀA) above ~4e9)."""


def condition_number(A: scipy.sparse.sparray) -> float:
    """``cond(A) = sqrt(λmax / λmin)`` of ``AᵀA`` by Lanczos; NaN when it does not converge.

    The smallest eigenvalue comes from shift-invert at 0 (one sparse factorization of AᵀA),
    so this needs AᵀA non-singular.
    """
    A = scipy.sparse.csr_array(A)
    H = (A.T @ A).tocsc()
    try:
        lmax = scipy.sparse.linalg.eigsh(H, k=1, which="LA", return_eigenvectors=False)[0]
        lmin = scipy.sparse.linalg.eigsh(H, k=1, sigma=0.0, which="LM", return_eigenvectors=False)[
            0
        ]
    except (scipy.sparse.linalg.ArpackError, RuntimeError, ValueError):
        return float("nan")
    if not lmin > 0.0:
        return float("nan")
    return float(np.sqrt(lmax / lmin))


def digits_kept(condition: float) -> float:
    """Decimal digits a backward-stable solve keeps at ``condition`` (0 when none left)."""
    if not math.isfinite(condition):
        return float("nan") if math.isnan(condition) else 0.0
    return max(0.0, DOUBLE_DIGITS - math.log10(max(condition, 1.0)))


def normal_equations_warning(cond_A: float) -> str | None:
    """One line when the normal equations lose digits that QR keeps, else None.

    Parameters
    ----------
    cond_A : float
        ``cond(A)`` of the whitened system (`condition_number`); NaN: it could not be
        estimated (AᵀA singular in double precision), which is warned about too.
    """
    if math.isnan(cond_A):
        return (
            "cond(AᵀA) could not be estimated (AᵀA is singular in double precision): "
            "estimates from the normal equations (default, pinv, lu*, cholmod) are unreliable; "
            "QR on A (qr, qr_colamd) is the better bet"
        )
    normal, qr = digits_kept(cond_A**2), digits_kept(cond_A)
    if normal >= NORMAL_EQUATIONS_MIN_DIGITS:
        return None
    return (
        f"cond(A) ≈ {cond_A:.1e}, cond(AᵀA) ≈ {cond_A**2:.1e}: solvers of the normal "
        f"equations (default, pinv, lu*, cholmod) keep about {normal:.0f} digits, QR on A "
        f"(qr, qr_colamd) about {qr:.0f}; trust the QR estimate"
    )
