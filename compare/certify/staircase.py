"""Out of a local minimum: SE-Sync's Riemannian staircase, then rounding back to rank 1.

A stationary point ``U (2N, r)`` that fails the certificate has an eigenvector ``v`` of
``S`` with ``vᵀ S v = lambda_min < 0``. Lifted to rank ``r + 1`` as ``[U, 0]``, the point is
a saddle and ``[0, v]`` a direction of negative curvature: along it (retracted) the cost
falls by ``alpha² lambda_min`` to second order. From there the local search
(`compare.certify.local_search.descend`) finds a stationary point of rank ``r + 1``, which
is certified in turn; this repeats up to `MAX_RANK`. A certified point of any rank is an
optimum of the semidefinite relaxation; it is rounded to rank 1 (the top singular vector of
its rotation rows, each rotation normalized, translations optimal for those rotations),
descended at rank 1 and certified again: when the relaxation is tight (its optimum has rank
1, as for the field's planar graphs at their noise levels) that is the relaxed cost's
global optimum.

Reference: Rosen et al., *SE-Sync* (IJRR 2019), Alg. 1 (the staircase), Alg. 2 (rounding),
sec. 4.1.2 (the saddle escape along ``lambda_min``'s eigenvector); Boumal, *A Riemannian
low-rank method for optimization over semidefinite matrices with block-diagonal
constraints* (2015).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .certificate import Certificate, certify_point
from .cholesky import Cholesky
from .local_search import Stationary, descend, normalize
from .relaxation import Relaxation

MAX_RANK = 6
"""Highest rank of the staircase. SE-Sync's planar runs certify at rank 2-3 (its paper's
Table 2 and ours, docs/certificate.md); the budget is stated in every report that hits it."""

RUNG_STEPS = 200
"""Most Newton steps at a lifted rank: from a saddle the search needs more steps than from
an estimate (tens, `compare.certify.local_search.MAX_STEPS` is for the latter)."""

MAX_ROUNDS = 3
"""Climbs, each ending in a rounding to rank 1, before the escape gives up (a rounded point
that is not certified is climbed from again)."""

MAX_HALVINGS = 40
"""Halvings of the escape step before the lift is given up (the cost must fall)."""


@dataclass(frozen=True)
class Rung:
    """One rank of the staircase."""

    rank: int
    """``r``."""
    start_cost: float
    """Relaxed cost after the escape step onto this rank."""
    stationary: Stationary
    """Where the local search stopped."""
    certificate: Certificate
    """Its certificate."""


@dataclass(frozen=True)
class Escape:
    """The staircase from a failed certificate to a rank-1 point."""

    rungs: tuple[Rung, ...]
    """Each lifted rank, in order."""
    rounded: Stationary
    """The rank-1 point after rounding and descent."""
    certificate: Certificate
    """Its certificate."""
    budget_hit: bool
    """`MAX_RANK` reached without a certified rung."""


def _lift_step(rel: Relaxation, U: np.ndarray, cert: Certificate) -> tuple[np.ndarray, float]:
    """``[U, 0] + alpha [0, v]`` retracted, with the largest ``alpha = sqrt(n) / 2^k``
    (``v`` of unit norm) that lowers the cost; the point and its cost."""
    base = np.hstack([U, np.zeros((U.shape[0], 1))])
    xi = np.zeros_like(base)
    xi[:, -1] = cert.direction * np.sqrt(rel.n_poses)
    f0 = rel.cost(U)
    alpha = 1.0
    for _ in range(MAX_HALVINGS):
        trial = normalize(rel, base + alpha * xi)
        cost = rel.cost(trial)
        if cost < f0:
            break
        alpha /= 2.0
    return trial, cost  # the last (smallest) step when none lowered the cost


def round_to_rank_one(rel: Relaxation, U: np.ndarray) -> np.ndarray:
    """Rank-1 ``x (2N, 1)`` from ``U``: rotations from the top right singular vector of the
    rotation rows, normalized; translations optimal for them (pose 0's at the origin)."""
    rot = U[rel.rotation_rows]
    _, _, Vt = np.linalg.svd(rot, full_matrices=False)
    u = (rot @ Vt[0]).reshape(rel.n_poses, 2)
    u /= np.linalg.norm(u, axis=1)[:, None]
    x = np.zeros(rel.n_rows)
    x[rel.rotation_rows] = u.ravel()
    n_t = 2 * (rel.n_poses + rel.n_landmarks)
    keep = np.arange(2, n_t)
    M = rel.M
    tt = Cholesky(M[keep][:, keep])
    if not tt.refactor():
        raise RuntimeError("translation block not positive definite: is the graph connected?")
    x[keep] = -tt.solve(M[keep][:, rel.rotation_rows] @ x[rel.rotation_rows])
    return x[:, None]


def _climb(
    rel: Relaxation,
    U: np.ndarray,
    cert: Certificate,
    max_rank: int,
    say: Callable[[str], None],
) -> tuple[list[Rung], np.ndarray, bool]:
    """Lift and descend until a converged rung is certified or ``max_rank``; the rungs,
    the last point, and whether it is certified."""
    rungs: list[Rung] = []
    current, ok = U, False
    while current.shape[1] < max_rank:
        start, start_cost = _lift_step(rel, current, cert)
        say(f"escape: rank {current.shape[1] + 1}, relaxed cost {start_cost:.10g}")
        st = descend(rel, start, max_steps=RUNG_STEPS)
        cert = certify_point(rel, st.U)
        current = st.U
        rungs.append(Rung(current.shape[1], start_cost, st, cert))
        ok = cert.certified and st.converged
        if ok:
            break
    return rungs, current, ok


def escape(
    rel: Relaxation,
    U: np.ndarray,
    cert: Certificate,
    *,
    max_rank: int = MAX_RANK,
    max_rounds: int = MAX_ROUNDS,
    progress: Callable[[str], None] | None = None,
) -> Escape:
    """Climb from the uncertified stationary point ``U`` (certificate ``cert``) to a
    certified rung or ``max_rank``, round to rank 1, descend and certify; again from the
    rounded point, up to ``max_rounds`` times, while the rank-1 point is not certified."""
    say = progress or (lambda _: None)
    rungs: list[Rung] = []
    climbed_ok = False
    for _ in range(max_rounds):
        new, top, climbed_ok = _climb(rel, U, cert, max_rank, say)
        rungs += new
        say(f"escape: rounding rank {top.shape[1]} to rank 1")
        rounded = descend(rel, round_to_rank_one(rel, top))
        cert = certify_point(rel, rounded.U)
        if cert.certified and rounded.converged:
            break
        U = rounded.U
    return Escape(tuple(rungs), rounded, cert, not climbed_ok)
