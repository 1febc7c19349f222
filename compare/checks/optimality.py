"""How far an estimate is from the optimum of the exact cost, and what the arithmetic can
resolve there: the two numbers every agreement verdict is derived from.

At an estimate ``x`` with the exact whitened system ``A, b = r(x)`` (`compare.problem`)::

    step       d = (AᵀA)⁻¹ Aᵀ b                    one exact Gauss-Newton step
    decrement  λ = ||A d|| = sqrt(gᵀ H⁻¹ g)        g = Aᵀb, H = AᵀA     [σ]
               λ² is the chi2 decrease that step predicts; λ the step's length in the
               whitened metric (standard deviations of the estimate)

Rounding: each whitened residual component ``r_i`` is computed from operands of whitened
magnitude ``|b_i|`` (the result), ``(|A| |x|)_i`` (each variable's value times the row's
sensitivity to it, headings in rad) and ``(|W| |z|)_i`` (the measurement), through at most
`ROUNDINGS` floating-point operations, so (Higham, "Accuracy and Stability of Numerical
Algorithms", 2002, §3.1)::

    |fl(r_i) - r_i| <= rho_i = gamma_k (|b_i| + (|A| |x|)_i + (|W| |z|)_i)
    gamma_k = k u / (1 - k u)
    eps_r    = ||rho||                                      rounding of r, in σ
    eps_chi2 = 2 sum_i |r_i| rho_i + eps_r² + gamma_m chi2  rounding of chi2 = ||r||²: its
                                                            terms', then their sum (m rows,
                                                            recursive summation, the worst
                                                            either backend uses)
    tau      = sqrt(eps_chi2)                               the resolution [σ]

An estimate is *optimal* when ``λ <= tau``: the decrease one more exact step predicts
(``λ²``) is within the rounding of chi2 itself, so the arithmetic cannot tell the estimate
from the optimum by its cost. ``tau >= eps_r``: with noise-free data (``r ~ 0``, chi2 ~ 0)
the floor is the rounding of the residual, which bounds the error of the computed ``λ``
(``A H⁻¹ Aᵀ`` is a projection: it does not amplify ``fl(r) - r``). No figure here was
measured: ``u`` is IEEE double's unit roundoff and `ROUNDINGS` a count of operations.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse

from ..problem import Estimate, Problem

UNIT_ROUNDOFF = 2.0**-53
"""``u`` of IEEE 754 double precision (round to nearest)."""

ROUNDINGS = 32
"""``k`` of ``gamma_k``: an upper count of the rounded operations behind one whitened residual
component in native's formulas. The longest chain is a relative pose in GTSAM's convention:
``p_i⁻¹ p_j`` (rotate a difference: 1 subtraction, 2 products, 1 sum, sin/cos each within
1 ulp: 6), composed with ``z⁻¹`` (6), ``Logmap`` (atan2, the ``θ/2 cot(θ/2)`` factor and a
2×2 product: 5), whitening by ``R`` (3 products, 2 sums: 5) — 22; rounded up to the next
power of two for libm's argument reduction and for the course's wrapped bearings."""

GAMMA = ROUNDINGS * UNIT_ROUNDOFF / (1.0 - ROUNDINGS * UNIT_ROUNDOFF)
"""``gamma_k`` for ``k = ROUNDINGS``."""


@dataclass(frozen=True)
class Optimality:
    """One estimate's distance from the exact optimum, and the arithmetic's resolution there."""

    label: str
    """Who produced the estimate."""
    chi2: float
    """The exact cost ``||r||²`` at the estimate (twice GTSAM's error)."""
    decrement: float
    """``λ`` [σ]: the length of one more exact Gauss-Newton step in the whitened metric;
    NaN when the estimate is not finite or the system cannot be factorized."""
    residual_rounding: float
    """``eps_r = ||rho||`` [σ], the bound on the rounding of the whitened residual."""
    chi2_rounding: float
    """``eps_chi2`` [chi2 units], the bound on the rounding of chi2."""

    @property
    def resolution(self) -> float:
        """``tau = sqrt(eps_chi2)`` [σ]: the smallest decrement the arithmetic resolves."""
        return math.sqrt(self.chi2_rounding)

    @property
    def decrease(self) -> float:
        """``λ²``: the chi2 decrease one more exact step predicts."""
        return self.decrement**2

    @property
    def optimal(self) -> bool:
        """``λ <= tau`` (a NaN decrement is not optimal)."""
        return bool(self.decrement <= self.resolution)

    def describe(self) -> str:
        """``λ 7.6e-09 σ (one more exact step lowers chi2 by 5.8e-17; resolution 5.9e-05 σ)``."""
        return (
            f"λ {self.decrement:.2e} σ: one more exact Gauss-Newton step lowers chi2 "
            f"{self.chi2:.10g} by {self.decrease:.2e}; the rounding of chi2 resolves "
            f"{self.chi2_rounding:.2e} (τ = {self.resolution:.2e} σ)"
        )

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form (NaN becomes None)."""
        return {
            "label": self.label,
            "chi2": _json(self.chi2),
            "decrement": _json(self.decrement),
            "decrease": _json(self.decrease),
            "residual_rounding": _json(self.residual_rounding),
            "chi2_rounding": _json(self.chi2_rounding),
            "resolution": _json(self.resolution),
            "optimal": self.optimal,
        }


@dataclass(frozen=True, eq=False)
class Linearized:
    """An estimate's exact system, kept for the checks that reuse it (`separation`)."""

    estimate: Estimate
    A: scipy.sparse.csr_array
    """Whitened Jacobian (n_rows, n_cols)."""
    b: np.ndarray
    """Whitened residual (n_rows,)."""
    optimality: Optimality


def rounding(
    A: scipy.sparse.sparray, b: np.ndarray, x: np.ndarray, measured: np.ndarray | None = None
) -> np.ndarray:
    """``rho (n_rows,)``: the bound on each whitened residual component's rounding (module
    docstring), from the system ``A, b`` at the state ``x`` (`Problem.state`) and the
    whitened measurement magnitudes ``|W| |z|`` (`Problem.measured`, None: 0)."""
    magnitude = np.abs(b) + abs(A) @ np.abs(x)
    if measured is not None:
        magnitude = magnitude + measured
    return GAMMA * magnitude


def rounding_bounds(
    problem: Problem, estimate: Estimate, A: scipy.sparse.sparray, b: np.ndarray
) -> tuple[float, float]:
    """``(eps_r, eps_chi2)`` at ``estimate`` from its system ``A, b`` (module docstring)."""
    rho = rounding(A, b, problem.state(estimate), problem.measured)
    eps_r = float(np.linalg.norm(rho))
    m = b.size
    summation = m * UNIT_ROUNDOFF / (1 - m * UNIT_ROUNDOFF) * float(b @ b)
    return eps_r, float(2.0 * np.abs(b) @ rho + eps_r**2 + summation)


def linearized(problem: Problem, estimate: Estimate) -> Linearized:
    """``estimate``'s exact system and its `Optimality` in ``problem``.

    Raises
    ------
    ValueError
        When the estimate does not fit the problem (one line).
    """
    problem.check(estimate)
    nan = math.nan
    if not estimate.finite:
        empty = scipy.sparse.csr_array((problem.n_rows, problem.n_cols))
        opt = Optimality(estimate.label, nan, nan, nan, nan)
        return Linearized(estimate, empty, np.full(problem.n_rows, nan), opt)
    A, b = problem.linearize(estimate)
    A = scipy.sparse.csr_array(A)
    chi2 = float(b @ b)
    eps_r, eps_chi2 = rounding_bounds(problem, estimate, A, b)
    decrement = _decrement(A, b)
    opt = Optimality(estimate.label, chi2, decrement, eps_r, eps_chi2)
    return Linearized(estimate, A, np.asarray(b, dtype=float), opt)


def optimality(problem: Problem, estimate: Estimate) -> Optimality:
    """``estimate``'s distance from the exact optimum of ``problem`` (module docstring)."""
    return linearized(problem, estimate).optimality


def _decrement(A: scipy.sparse.csr_array, b: np.ndarray) -> float:
    """``||A (AᵀA)⁻¹ Aᵀ b||``; NaN when ``AᵀA`` cannot be factorized."""
    H = scipy.sparse.csc_array(A.T @ A)
    g = A.T @ b
    try:
        solve = _factorize(H)
        d = np.asarray(solve(g)).reshape(-1)
    except (RuntimeError, ValueError, ArithmeticError) as exc:
        if "singular" in str(exc).lower() or "positive definite" in str(exc).lower():
            return math.nan
        raise
    if not np.all(np.isfinite(d)):
        return math.nan
    return float(np.linalg.norm(A @ d))


def _factorize(H: scipy.sparse.csc_array) -> Callable[[np.ndarray], np.ndarray]:
    """A solver of ``H d = g``: CHOLMOD where scikit-sparse is installed, SuperLU otherwise."""
    try:
        cholmod = importlib.import_module("sksparse.cholmod")
    except (ImportError, OSError):
        import scipy.sparse.linalg  # only without CHOLMOD: start-up of verify

        return scipy.sparse.linalg.splu(H, permc_spec="MMD_AT_PLUS_A").solve
    try:
        return cholmod.cholesky(H, ordering_method="amd")
    except cholmod.CholmodNotPositiveDefiniteError as exc:
        raise ValueError("not positive definite") from exc


def _json(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None
