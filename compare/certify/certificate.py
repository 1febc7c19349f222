"""The certificate of a stationary point: is ``S = M - Lambda`` positive semidefinite?

At a stationary point ``U`` of the relaxed cost (`compare.certify.local_search`) the
multipliers ``lambda_i = <U_i, (M U)_i>`` make ``S U = 0``. If ``S ⪰ 0``, ``U Uᵀ`` is optimal
for the semidefinite relaxation (whose dual is ``max sum lambda_i s.t. S(lambda) ⪰ 0``), and
a rank-1 ``U`` is the global optimum of the relaxed cost: for every feasible ``Y``::

    f(Y) = tr(Yᵀ S Y) + sum_i lambda_i >= sum_i lambda_i = f(U)

``S`` is judged with pose 0's translation rows removed (the translation gauge; ``U`` moved
so that pose 0 is at the origin, whereupon its global-rotation null vector survives), so
that at an exact stationary point ``lambda_min = 0`` exactly.

**The test** is a sparse ``LDLᵀ`` factorization of ``S + sigma I``, all pivots positive iff
``lambda_min(S) > -sigma``, up to its rounding. The tolerance ``eta`` is derived, never
chosen:

- ``eta_stat = 2 ||S Q||_F``, ``Q`` an orthonormal basis of ``range(U)``: the norm of the
  smallest symmetric change of ``M`` that makes ``U`` exactly stationary (a point a little
  off stationarity is judged as the exact stationary point of a data matrix that close to
  the file's);
- ``eps_form = gamma_k (||(|A|ᵀ|A|)||_inf + max |lambda|)``: the rounding of forming ``S``
  (``k`` = `compare.checks.optimality.ROUNDINGS`);
- ``eps_chol = gamma_{c+1} || |L| D |L|ᵀ ||_inf`` from the computed factor (``c`` its
  largest column count): Higham's backward error of the factorization (Thm 10.3).

``eta = eta_stat + eps_form + 2 eps_chol``; certified when the factorization of
``S + (eta_stat + eps_form + eps_chol) I`` succeeds (the shift is raised by factors of 4
from ``eta_stat + eps_form`` until one succeeds; that factor gives ``eps_chol``). Then
``f(Y) >= f(U) - eta ||Y||²`` for every feasible ``Y``: `Certificate.scale` turns ``eta``
into a bound on the cost. ``lambda_min`` and its eigenvector come from shift-invert
Lanczos (ARPACK) with the last positive definite factor as ``(S + sigma I)⁻¹``: the
eigenvalue nearest ``-sigma`` is the smallest.

Reference: Rosen et al., *SE-Sync* (IJRR 2019), Thm 7 and sec. 4.2 (verification);
Carlone & Dellaert, *Duality-based verification techniques for 2D SLAM* (ICRA 2015);
Rosen, *Scalable low-rank semidefinite programming for certifiably correct machine
perception* (WAFR 2020): the Cholesky test of ``S + eta I``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from ..checks.optimality import ROUNDINGS
from ..errors import NumericalFailure
from .cholesky import Cholesky
from .local_search import certificate_matrix, multipliers
from .relaxation import Relaxation

EPS = float(np.finfo(float).eps)
U_ROUND = EPS / 2

BRACKET = 4.0
"""Factor by which the shift moves down while the factorization fails."""

NCV = 8
"""Lanczos vectors of the shift-invert eigensolver (ARPACK's ``ncv``; its default is 20):
with the shift just below ``lambda_min`` the wanted eigenvalue of ``(S + sigma I)⁻¹``
dominates the rest by orders of magnitude, and a short basis converges in a few solves."""

MAX_BRACKETS = 60
"""Shifts tried before ``lambda_min`` is reported from the last one alone (``4^60 eta``
exceeds any Gershgorin bound of a double-precision matrix's spectrum)."""


def gamma(k: int) -> float:
    """``gamma_k = k u / (1 - k u)``."""
    return k * U_ROUND / (1.0 - k * U_ROUND)


@dataclass(frozen=True, eq=False)
class Certificate:
    """The verdict on one stationary point of the relaxed cost."""

    rank: int
    """``r``: columns of the point."""
    lambda_min: float
    """Smallest eigenvalue of the anchored ``S`` (shift-invert Lanczos) [cost / unit²]."""
    eta: float
    """Tolerance: certified means ``lambda_min(S) >= -eta`` (anchored ``S``)."""
    eta_parts: dict[str, float]
    """``stationarity``, ``forming S``, ``factorization``: the parts of ``eta``."""
    certified: bool
    """The Cholesky test at ``-eta`` succeeded."""
    residual: float
    """``||S v - lambda_min v||`` of the returned eigenvector: the eigensolver's accuracy."""
    cost: float
    """``f(U)``."""
    scale: float
    """``||U||_F²`` with pose 0 at the origin: with ``S + eta I ⪰ 0``, every feasible ``Y``
    (pose 0 at the origin) has ``f(Y) >= f(U) - eta ||Y||_F²`` (``U`` stationary), so
    ``eta * scale`` bounds how far below ``f(U)`` a point of ``U``'s size can be."""
    direction: np.ndarray = field(repr=False)
    """Unit eigenvector of ``lambda_min``, shape (2N,) (pose 0's translation 0)."""
    factorizations: int = 0
    """Cholesky factorizations used (the test and the shifts)."""

    def to_json_dict(self) -> dict[str, Any]:
        """Plain floats for ``--json``."""
        return {
            "rank": self.rank,
            "lambda_min": self.lambda_min,
            "eta": self.eta,
            "eta_parts": dict(self.eta_parts),
            "certified": self.certified,
            "eigen_residual": self.residual,
            "scale": self.scale,
            "gap_bound": self.eta * self.scale if self.certified else None,
            "relaxed_cost": self.cost,
            "factorizations": self.factorizations,
        }


def _orthonormal_range(U: np.ndarray) -> np.ndarray:
    """An orthonormal basis of ``range(U)`` (columns of relative singular value > r eps)."""
    G = U.T @ U
    w, V = np.linalg.eigh(G)
    keep = w > U.shape[1] * EPS * w.max()
    return (U @ V[:, keep]) / np.sqrt(w[keep])


class _Anchored:
    """``S`` without pose 0's translation rows and columns (the gauge), and its factors
    ``S + sigma I``."""

    def __init__(self, rel: Relaxation, S: scipy.sparse.csc_array) -> None:
        keep = np.arange(2, rel.n_rows)
        self.S = scipy.sparse.csc_array(S[keep][:, keep])
        self.full = Cholesky(self.S)
        self.sigma = 0.0
        self.count = 0

    def test(self, sigma: float) -> bool:
        """Factor ``S + sigma I``; whether it is positive definite."""
        self.count += 1
        ok = self.full.refactor(sigma)
        if ok:
            self.sigma = sigma
        return ok


def _factor_rounding(chol: Cholesky) -> float:
    """``gamma_{c+1} || |L| D |L|ᵀ ||_inf`` of the last factor, all ``D > 0`` (Higham Thm
    10.3 for the Cholesky factor ``L D^½``)."""
    L, D = chol.LD()
    L = abs(L)
    counts = np.diff(L.indptr)
    ones = np.ones(L.shape[0])
    return gamma(int(counts.max()) + 1) * float(np.max(L @ (D * (L.T @ ones))))


def certify_point(rel: Relaxation, U: np.ndarray, *, seed: int = 0) -> Certificate:
    """The `Certificate` of a stationary point ``U (2N, r)``.

    Parameters
    ----------
    rel : Relaxation
    U : ndarray, shape (2N, r)
        A stationary point (`compare.certify.local_search.descend`); rotation blocks of
        unit norm.
    seed : int
        Seed of the eigensolver's start vector (ARPACK's default start is random).
    """
    MU = rel.M @ U
    lam = multipliers(rel, U, MU)
    S = certificate_matrix(rel, lam)
    V = np.array(U, dtype=float)
    V[rel.translation_rows] -= np.tile(V[0:2], (rel.n_poses + rel.n_landmarks, 1))
    Q = _orthonormal_range(V[2:])  # pose 0 at the origin: range(U) survives the anchoring
    anchored = _Anchored(rel, S)
    eta_stat = 2.0 * float(np.linalg.norm(anchored.S @ Q))
    form = gamma(ROUNDINGS) * (rel.gram_bound + float(np.max(np.abs(lam))))
    certified, eta, chol_round = _test(anchored, eta_stat + form)
    if not anchored.full.ok:
        raise NumericalFailure(
            f"certificate: no shift up to 4^{MAX_BRACKETS} times the tolerance made S + sigma I "
            "positive definite: the point or the relaxation's data are not finite"
        )
    value, vector, residual = _lambda_min(anchored, seed)
    direction = np.concatenate([np.zeros(2), vector])
    return Certificate(
        rank=U.shape[1],
        lambda_min=value,
        eta=eta,
        eta_parts={"stationarity": eta_stat, "forming S": form, "factorization": chol_round},
        certified=certified,
        residual=residual,
        cost=rel.cost(U),
        scale=float(np.sum(V * V)),
        direction=direction,
        factorizations=anchored.count,
    )


def _test(red: _Anchored, base: float) -> tuple[bool, float, float]:
    """The Cholesky test: whether, eta, and the factorization's rounding ``eps_chol``.

    The shift moves up from ``base`` (stationarity and forming ``S``) by factors of
    `BRACKET` until the factorization succeeds; ``eps_chol`` comes from that factor, and
    ``eta = base + 2 eps_chol`` (the test's own rounding, and the bound's). Certified when a
    shift no larger than ``base + eps_chol`` succeeds (tested explicitly when the bracket
    overshot it). The last successful factor stays in ``red`` for the eigensolver.
    """
    shift = base if base > 0 else EPS
    k = 0
    while not red.test(shift) and k < MAX_BRACKETS:
        shift *= BRACKET
        k += 1
    chol = _factor_rounding(red.full) if red.full.ok else 0.0
    limit = base + chol
    eta = base + 2.0 * chol
    if red.full.ok and red.sigma <= limit:
        return True, eta, chol
    if red.full.ok and red.sigma / BRACKET < limit:  # the step over the limit: test it
        smallest = red.sigma
        if red.test(limit):
            return True, eta, chol
        red.test(smallest)
    return False, eta, chol


def _lambda_min(anchored: _Anchored, seed: int) -> tuple[float, np.ndarray, float]:
    """Smallest eigenvalue of the anchored ``S``, its unit eigenvector, and the residual
    (shift-invert Lanczos about the last positive definite shift)."""
    S = anchored.S
    n = S.shape[0]
    inv = scipy.sparse.linalg.LinearOperator((n, n), matvec=anchored.full.solve, dtype=float)
    v0 = np.random.default_rng(seed).standard_normal(n)
    vals, vecs = scipy.sparse.linalg.eigsh(
        S, k=1, sigma=-anchored.sigma, OPinv=inv, which="LM", v0=v0, tol=1e-10, ncv=NCV
    )
    v = vecs[:, 0] / np.linalg.norm(vecs[:, 0])
    value = float(vals[0])
    residual = float(np.linalg.norm(S @ v - value * v))
    return value, v, residual
