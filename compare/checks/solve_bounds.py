"""Floating-point error bounds of what a backend computes from ``H = AᵀA``: one Gauss-Newton
step ``d = H⁻¹ Aᵀ b`` and the blocks of the covariance ``H⁻¹``. The per-iteration and the
marginals checks take their tolerances from here (`compare.checks.iterations`,
`compare.checks.marginals`).

Cholesky is backward stable, and its error is invariant under a diagonal scaling: with
``D = diag(H)^{1/2}``, ``H_s = D⁻¹ H D⁻¹`` (unit diagonal) and ``R_s`` its computed
factor, each solve is exact for ``H + D E D`` with (Higham, "Accuracy and Stability of
Numerical Algorithms", 2002, Thm 10.3 and 10.4: the factorization and both triangular
solves, §10.1.1; forming ``AᵀA`` adds the inner-product bound of §3.1)::

    |E| <= gamma_{3c+1} |R_sᵀ| |R_s| + (gamma_{m_c} + 2 gamma_32) |A_s|ᵀ |A_s|
            c      the largest column count of the factor (the length of its inner
                   products), m_c the most rows of A in one column, A_s = A D⁻¹, and
                   gamma_32 the rounding of each Jacobian entry (`optimality.ROUNDINGS`)
    eta = ||E||_2 <= gamma_{3c+1} || |R_sᵀ||R_s| ||_2 + (...) || |A_s|ᵀ|A_s| ||_2

The two norms are of non-negative symmetric matrices, taken by power iteration (their
Perron root, a few sparse products): the growth the factor actually has, not the worst case
``c ||H_s||``. With ``kappa_s = λmax(H_s) / λmin(H_s)`` (Lanczos: ``λmax`` directly,
``λmin`` by shift-invert on the same factor) and ``mu = eta / λmin(H_s)``::

    covariance    ||Σ^{-1/2} (Σ̂ - Σ) Σ^{-1/2}||_2 <= mu       for any diagonal block Σ
                  of H⁻¹ (V = H⁻¹ E_i Σ^{-1/2} has VᵀHV = I, so ||D V||² <= 1/λmin(H_s))
    step          ||A (d̂ - d)|| <= max_{|v|<=w} ||H^{-1/2} v|| + max_{|v|<=|δg|} (...) + eps_r
                  w the componentwise bound of |δH d̂| (`step_bound`; at most mu ||A d̂||
                  in norm), `covariance_norm_bound` for the maxima
                  δg = fl(Aᵀb) - Aᵀb, |δg| <= (gamma_{m_c} + gamma_32) |A|ᵀ|b|; eps_r the
                  residual's rounding (`optimality`), which the projection A H⁻¹ Aᵀ does
                  not amplify

``mu`` is first order (``mu << 1``); where it is not, the bound says that the arithmetic
cannot resolve the covariance at all. No figure here was measured.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from .optimality import GAMMA, UNIT_ROUNDOFF

POWER_STEPS = 20
"""Power iterations before the Collatz-Wielandt bound of a Perron root is read (`_perron`):
more only tighten it; the bound holds after any number."""

DIRECT_COLUMNS = 256
"""Columns of ``H⁻¹`` solved for in `covariance_norm_bound`: those carrying the largest part
of the bounded vector; the rest are bounded through ``λmin``. More only tighten the bound."""

LANCZOS_TOL = 1e-3
"""Relative accuracy asked of ARPACK for the extreme eigenvalues of ``H_s``: a condition
number to three digits is all a bound needs."""


class Factor(NamedTuple):
    """A Cholesky factor of ``H``: ``H[perm][:, perm] = L Lᵀ``, and a solver of ``H x = y``."""

    L: scipy.sparse.csc_array
    perm: np.ndarray
    solve: Callable[[np.ndarray], np.ndarray]


def gamma(k: int) -> float:
    """``gamma_k = k u / (1 - k u)`` (Higham §3.1)."""
    return k * UNIT_ROUNDOFF / (1.0 - k * UNIT_ROUNDOFF)


@dataclass(frozen=True)
class SolveBound:
    """What the rounding of a Cholesky solve with ``H = AᵀA`` can change, and what from."""

    column_count: int
    """``c``: the largest number of non-zeros in a column of the factor."""
    rows_per_column: int
    """``m_c``: the most rows of ``A`` in one column."""
    growth: float
    """``|| |R_sᵀ||R_s| ||_2`` of the scaled factor (at least ``λmax(H_s)``)."""
    jacobian_growth: float
    """``|| |A_s|ᵀ|A_s| ||_2``."""
    lambda_min: float
    """``λmin(H_s)`` of the scaled information matrix."""
    lambda_max: float
    """``λmax(H_s)``."""

    @property
    def eta(self) -> float:
        """``||E||_2`` bound: the scaled backward error of one solve."""
        chol = gamma(3 * self.column_count + 1) * self.growth
        return chol + (gamma(self.rows_per_column) + 2 * GAMMA) * self.jacobian_growth

    @property
    def kappa(self) -> float:
        """``kappa_s``: the scaled condition number of ``H``."""
        return self.lambda_max / self.lambda_min

    @property
    def relative(self) -> float:
        """``mu = eta / λmin(H_s)``: the relative error of a covariance block (one side)."""
        return self.eta / self.lambda_min

    def describe(self) -> str:
        """``c 42, kappa_s 8.8e+07, growth 3.1 (Cholesky, Higham Thm 10.3-10.4): mu 4.1e-06``."""
        return (
            f"column count c {self.column_count}, scaled cond(AᵀA) {self.kappa:.1e}, factor "
            f"growth {self.growth:.2g}, Jacobian growth {self.jacobian_growth:.2g} "
            f"(Cholesky, Higham Thm 10.3-10.4): mu {self.relative:.1e}"
        )


@dataclass(frozen=True, eq=False)
class Conditioned:
    """``H = AᵀA`` of a whitened ``A``, factorized once, and its `SolveBound`: what the step
    and covariance bounds below are computed from."""

    A: scipy.sparse.csc_array
    """The whitened system matrix (m, n)."""
    H: scipy.sparse.csc_array
    """``AᵀA`` (n, n)."""
    d_inv: np.ndarray
    """``diag(H)^{-1/2}`` (n,)."""
    factor: Factor
    """Cholesky factor of ``H``."""
    bound: SolveBound
    """Its rounding figures."""

    def solve(self, y: np.ndarray) -> np.ndarray:
        """``H⁻¹ y`` for ``y`` (n,) or (n, k)."""
        return np.asarray(self.factor.solve(y)).reshape(y.shape)

    def step(self, b: np.ndarray) -> np.ndarray:
        """The Gauss-Newton step ``H⁻¹ Aᵀ b`` (n,)."""
        return self.solve(self.A.T @ b)

    def covariance_norm_bound(self, w: np.ndarray) -> float:
        """``max ||H^{-1/2} v||`` over ``|v| <= w`` entrywise, bounded [σ]: split ``w`` into
        the `DIRECT_COLUMNS` largest (scaled) entries ``B`` and the rest ``R``::

            ||H^{-1/2} v|| <= sqrt(w_Bᵀ |H⁻¹|_BB w_B) + ||D⁻¹ w_R|| / sqrt(λmin(H_s))

        (triangle inequality; ``vᵀ Σ v <= |v|ᵀ |Σ| |v|``; ``H⁻¹ = D⁻¹ H_s⁻¹ D⁻¹``)."""
        n = self.H.shape[0]
        scaled = self.d_inv * w
        order = np.argsort(-scaled)
        k = min(DIRECT_COLUMNS, int(np.count_nonzero(w)))
        big, rest = order[:k], order[k:]
        direct = 0.0
        if k:
            rhs = np.zeros((n, k), order="F")
            rhs[big, np.arange(k)] = 1.0
            block = self.solve(rhs)[big]
            direct = math.sqrt(max(float(w[big] @ np.abs(block) @ w[big]), 0.0))
        return direct + float(np.linalg.norm(scaled[rest])) / math.sqrt(self.bound.lambda_min)


def conditioned(A: scipy.sparse.sparray) -> Conditioned:
    """Factorize ``AᵀA`` of the whitened ``A`` (m, n) once and take its `SolveBound` (module
    docstring): the scaled factor is ``L_s = D⁻¹ L`` (rows permuted alike).

    Raises
    ------
    ValueError
        When ``AᵀA`` is not positive definite (one line).
    """
    A = scipy.sparse.csc_array(A)
    H = scipy.sparse.csc_array(A.T @ A)
    diag = H.diagonal()
    if not np.all(diag > 0):
        raise ValueError("AᵀA has an empty column: not positive definite")
    d_inv = 1.0 / np.sqrt(diag)
    factor = _cholesky(H)
    abs_L = abs(scipy.sparse.diags_array(d_inv[factor.perm]) @ factor.L)
    abs_A = abs(A @ scipy.sparse.diags_array(d_inv))
    n = H.shape[0]
    growth = _perron(lambda v: abs_L @ (abs_L.T @ v), n)
    jacobian = _perron(lambda v: abs_A.T @ (abs_A @ v), n)
    H_s = scipy.sparse.csc_array(
        scipy.sparse.diags_array(d_inv) @ H @ scipy.sparse.diags_array(d_inv)
    )

    def solve_s(v: np.ndarray) -> np.ndarray:  # H_s⁻¹ = D H⁻¹ D
        return np.asarray(factor.solve(v / d_inv)).reshape(-1) / d_inv

    lmax, lmin = _extremes(H_s, solve_s)
    bound = SolveBound(
        column_count=int(np.diff(scipy.sparse.csc_array(factor.L).indptr).max(initial=0)),
        rows_per_column=int(np.diff(A.indptr).max(initial=0)),
        growth=max(growth, lmax),
        jacobian_growth=max(jacobian, lmax),
        lambda_min=lmin,
        lambda_max=lmax,
    )
    return Conditioned(A, H, d_inv, factor, bound)


def step_bound(c: Conditioned, b: np.ndarray, eps_r: float) -> float:
    """``||A (d̂ - d)||`` bound [σ] for one side's Gauss-Newton step of ``(A, b)`` (module
    docstring), componentwise: ``|δH d̂| <= w``, ``w = gamma_{3c+1} |Rᵀ||R| |d̂| + (gamma_{m_c}
    + 2 gamma_32) |A|ᵀ|A| |d̂|`` (Higham Thm 10.4: factorization and both triangular solves),
    then the covariance norm bound of ``w`` and of ``|δg|``."""
    bound, factor = c.bound, c.factor
    abs_A, abs_L, abs_d = abs(c.A), abs(factor.L), np.abs(c.step(b))
    through_factor = np.empty_like(abs_d)
    through_factor[factor.perm] = abs_L @ (abs_L.T @ abs_d[factor.perm])
    w = gamma(3 * bound.column_count + 1) * through_factor
    w += (gamma(bound.rows_per_column) + 2 * GAMMA) * (abs_A.T @ (abs_A @ abs_d))
    dg = (gamma(bound.rows_per_column) + GAMMA) * (abs_A.T @ np.abs(b))
    return c.covariance_norm_bound(w) + c.covariance_norm_bound(dg) + eps_r


def jacobian_term(c: Conditioned, b: np.ndarray, E_A: scipy.sparse.sparray) -> float:
    """``||A (d' - d)||`` bound [σ] when the other side's Jacobian differs from ``A`` by at
    most ``E_A`` entrywise (its first rows; damping rows below are the same)::

        d' - d = H⁻¹ (δAᵀ r - Aᵀ δA d),   r = b - A d
        ||A (d' - d)|| <= max_{|v| <= E_Aᵀ|r|} ||H^{-1/2} v|| + ||E_A |d|||

    to first order in ``δA`` (the first term by `Conditioned.covariance_norm_bound`)."""
    d = c.step(b)
    E = scipy.sparse.csr_array(E_A)
    r = np.abs(b - c.A @ d)[: E.shape[0]]
    return c.covariance_norm_bound(E.T @ r) + float(np.linalg.norm(E @ np.abs(d)))


def block_relative_bounds(
    c: Conditioned,
    blocks: Sequence[np.ndarray],
    jacobian_error: scipy.sparse.sparray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per diagonal block of ``H⁻¹`` (its column indices), bounds on the relative error
    ``||Σ^{-1/2} (Σ̂ - Σ) Σ^{-1/2}||_2``, componentwise, each shape (len(blocks),)::

        Σ̂ - Σ ~= -E_Bᵀ H⁻¹ δH H⁻¹ E_B,   V = H⁻¹ E_B Σ^{-1/2}   (n, w)
        error <= || |V|ᵀ W |V| ||_2
        rounding   W = gamma_{3c+1} |Rᵀ||R| + (gamma_{m_c} + 2 gamma_32) |A|ᵀ|A|   one side
        jacobian   error <= 2 ||E_A |V|||_2    the other side's Jacobian differing from A by
                                              at most E_A entrywise (``jacobian_error``):
                                              Vᵀ δH V = (δA V)ᵀ(A V) + (A V)ᵀ(δA V), and
                                              ||A V|| = 1 (VᵀHV = I)

    (Higham Thm 10.3-10.4, first order); the rounding one is at most ``mu``
    (`SolveBound.relative`) and usually far below it. An empty block has bounds 0; a block
    whose ``Σ`` is not positive definite NaN."""
    out = np.zeros(len(blocks))
    sizes = [len(b) for b in blocks]
    if not sum(sizes):
        return out, out.copy()
    n = c.H.shape[0]
    cols = np.concatenate([np.asarray(b, dtype=np.int64) for b in blocks if len(b)])
    rhs = np.zeros((n, cols.size), order="F")
    rhs[cols, np.arange(cols.size)] = 1.0
    X = c.solve(rhs)
    V = np.zeros_like(X)
    start = 0
    for k, idx in enumerate(blocks):
        w = len(idx)
        if not w:
            continue
        part = slice(start, start + w)
        sigma = 0.5 * (X[idx, part] + X[idx, part].T)
        vals, vecs = np.linalg.eigh(sigma)
        if not np.all(vals > 0):
            out[k] = np.nan
        else:
            V[:, part] = X[:, part] @ (vecs / np.sqrt(vals)) @ vecs.T
        start += w
    bound, factor = c.bound, c.factor
    abs_V, abs_L, abs_A = np.abs(V), abs(factor.L), abs(c.A)
    through = np.empty_like(abs_V)
    through[factor.perm] = abs_L @ (abs_L.T @ abs_V[factor.perm])
    W = gamma(3 * bound.column_count + 1) * through
    W += (gamma(bound.rows_per_column) + 2 * GAMMA) * (abs_A.T @ (abs_A @ abs_V))
    E_V = None
    if jacobian_error is not None:
        E_V = scipy.sparse.csr_array(jacobian_error) @ abs_V
    jac = out.copy()
    start = 0
    for k, w in enumerate(sizes):
        if w and not np.isnan(out[k]):
            part = slice(start, start + w)
            out[k] = float(np.linalg.norm(abs_V[:, part].T @ W[:, part], 2))
            if E_V is not None:
                jac[k] = 2.0 * float(np.linalg.norm(E_V[:, part], 2))
        start += w
    return out, jac


def _perron(matvec: Callable[[np.ndarray], np.ndarray], n: int) -> float:
    """An upper bound of the largest eigenvalue of a non-negative matrix ``M`` with a positive
    diagonal: ``max_i (M v)_i / v_i`` for the positive ``v`` that `POWER_STEPS` power
    iterations from the all-ones vector reach (Collatz-Wielandt: it holds for any positive
    ``v``, and approaches the eigenvalue as ``v`` does its Perron vector)."""
    v = np.ones(n)
    for _ in range(POWER_STEPS):
        w = matvec(v)
        top = float(w.max(initial=0.0))
        if not top > 0.0:
            return 0.0
        v = np.maximum(w / top, np.finfo(float).tiny)
    return float(np.max(matvec(v) / v, initial=0.0))


def _extremes(
    H_s: scipy.sparse.csc_array, solve: Callable[[np.ndarray], np.ndarray]
) -> tuple[float, float]:
    """``(λmax, λmin)`` of ``H_s`` by Lanczos (shift-invert on the factor for ``λmin``)."""
    n = H_s.shape[0]
    if n <= 2:
        w = np.linalg.eigvalsh(H_s.toarray())
        return float(w[-1]), float(w[0])
    eigsh = scipy.sparse.linalg.eigsh
    lmax = float(eigsh(H_s, k=1, which="LA", tol=LANCZOS_TOL, return_eigenvectors=False)[0])
    inverse = scipy.sparse.linalg.LinearOperator(
        H_s.shape, matvec=lambda v: np.asarray(solve(v)).reshape(-1), dtype=float
    )
    lmin = float(
        eigsh(H_s, k=1, sigma=0.0, OPinv=inverse, tol=LANCZOS_TOL, return_eigenvectors=False)[0]
    )
    return lmax * (1 + LANCZOS_TOL), lmin * (1 - LANCZOS_TOL)


def _cholesky(H: scipy.sparse.csc_array) -> Factor:
    """The `Factor` of ``H``: CHOLMOD (AMD) where scikit-sparse is installed, SuperLU
    otherwise (no pivoting, symmetric ordering: its ``U`` scaled to ``Lᵀ``)."""
    try:
        cholmod = importlib.import_module("sksparse.cholmod")
    except (ImportError, OSError):
        try:
            lu = scipy.sparse.linalg.splu(
                H,
                permc_spec="MMD_AT_PLUS_A",
                diag_pivot_thresh=0.0,
                options={"SymmetricMode": True},
            )
        except RuntimeError as exc:  # "Factor is exactly singular"
            raise ValueError("AᵀA is singular") from exc
        u = lu.U.diagonal()
        if not np.all(u > 0):
            raise ValueError("AᵀA is not positive definite") from None
        L = scipy.sparse.csc_array(lu.L @ scipy.sparse.diags_array(np.sqrt(u)))
        return Factor(L, np.asarray(lu.perm_c), lu.solve)
    try:
        factor = cholmod.cholesky(H, ordering_method="amd")
        L = factor.L()  # an LDLᵀ with a negative D is refused only here
    except cholmod.CholmodNotPositiveDefiniteError as exc:
        raise ValueError("AᵀA is not positive definite") from exc
    return Factor(scipy.sparse.csc_array(L), np.asarray(factor.P()), factor)
