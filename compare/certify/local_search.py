"""A stationary point of the lifted relaxed cost: Riemannian Newton with Levenberg damping.

At rank ``r`` the variable is ``U (2N, r)`` (`compare.certify.relaxation`): translation
blocks free, each rotation block on the unit sphere of ``R^{2 x r}``. With the multipliers
``lambda_i = <U_i, (M U)_i>`` and ``S = M - Lambda`` (``Lambda`` = ``lambda_i I_2`` on the
rotation rows, 0 elsewhere)::

    grad f(U) = 2 S U                      (Riemannian gradient; tangent at U)
    Hess f(U)[xi] = 2 P_U(S xi)            (P_U: projection on the tangent space)

Each step solves ``Bᵀ (S ⊗ I_r) B d + mu d = -Bᵀ vec(S U)`` with ``B`` an orthonormal basis
of the tangent space (a Householder basis per rotation block), by sparse Cholesky; a step
is accepted when the cost falls by a positive share of what the model predicts, then
retracted (each rotation block normalized). ``mu`` grows by 10 until the damped Hessian is
positive definite (its floor rises to the last value that failed) and shrinks after good
steps (the floor by 3); at rank 1 the first step starts above the curvature of the rotation
gauge (the whole map turned about pose 0), slightly negative away from stationarity, which
no smaller damping survives. Near a non-degenerate minimum this is Newton's method,
quadratically convergent, which is what the certificate needs (its tolerance grows with the
distance from stationarity, `compare.certify.certificate`).

Reference: Absil, Mahony, Sepulchre, *Optimization Algorithms on Matrix Manifolds* (2008),
ch. 6-7 (Riemannian Newton and trust regions); Boumal, *An Introduction to Optimization on
Smooth Manifolds* (2023), sec. 7.7 (the sphere's Hessian).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse

from .cholesky import Cholesky
from .relaxation import Relaxation

MAX_STEPS = 60
"""Most accepted steps of one local search. Newton from a point of the same basin needs a
handful; a search that started at a saddle (a staircase lift) tens."""

MAX_DAMPING = 1e12
"""The search stops (not converged) when the damping reaches this multiple of ``M``'s
largest diagonal entry: the step is then below the cost's resolution in every direction."""

MAX_EXTRAPOLATIONS = 10
"""Doublings of an accepted step tried along its direction (`_extrapolate`)."""

GAIN = 1e-4
"""A step is accepted when the cost falls by more than this share of the model's predicted
decrease (Nocedal & Wright's trust-region ``eta``)."""

EPS = float(np.finfo(float).eps)


@dataclass(frozen=True)
class Stationary:
    """Where a local search stopped."""

    U: np.ndarray
    """The point, shape (2N, r)."""
    cost: float
    """``f(U)``."""
    gradient: float
    """``||S U||_F`` at ``U`` (half the Riemannian gradient's norm)."""
    steps: int
    """Accepted steps."""
    converged: bool
    """The cost stopped falling above its rounding (not the step budget)."""


def multipliers(rel: Relaxation, U: np.ndarray, MU: np.ndarray | None = None) -> np.ndarray:
    """``lambda_i = <U_i, (M U)_i>_F`` per rotation, shape (n,)."""
    MU = rel.M @ U if MU is None else MU
    rot = rel.rotation_rows
    prod = (U[rot] * MU[rot]).reshape(rel.n_poses, 2, -1)
    return prod.sum(axis=(1, 2))


def certificate_matrix(rel: Relaxation, lam: np.ndarray) -> scipy.sparse.csc_array:
    """``S = M - Lambda``, shape (2N, 2N)."""
    diag = np.zeros(rel.n_rows)
    diag[rel.rotation_rows] = np.repeat(lam, 2)
    return scipy.sparse.csc_array(rel.M - scipy.sparse.diags_array(diag))


def normalize(rel: Relaxation, U: np.ndarray) -> np.ndarray:
    """``U`` with every rotation block scaled to unit Frobenius norm (the retraction)."""
    out = np.array(U, dtype=float)
    rot = out[rel.rotation_rows].reshape(rel.n_poses, -1)
    norms = np.linalg.norm(rot, axis=1)
    out[rel.rotation_rows] = (rot / norms[:, None]).reshape(-1, U.shape[1])
    return out


class _Blocks:
    """The 2x2 block structure of ``M`` (BSR), computed once per relaxation."""

    def __init__(self, rel: Relaxation) -> None:
        Mb = scipy.sparse.bsr_array(rel.M, blocksize=(2, 2))
        Mb.sort_indices()
        self.indptr, self.indices, self.data = Mb.indptr, Mb.indices, np.array(Mb.data)
        n_blocks = len(self.indptr) - 1
        self.rows = np.repeat(np.arange(n_blocks), np.diff(self.indptr))
        first_rot = rel.n_poses + rel.n_landmarks
        diag = (self.rows == self.indices) & (self.rows >= first_rot)
        self.diag_rot = np.flatnonzero(diag)
        self.diag_rot_var = self.rows[self.diag_rot] - first_rot
        self.diag = np.flatnonzero(self.rows == self.indices)
        self.first_rot = first_rot
        self.n_blocks = n_blocks


def _basis(rel: Relaxation, U: np.ndarray) -> np.ndarray:
    """``B (N, 2, r, 2r)``: per variable an orthonormal basis of its tangent space in the
    order of its block ``(row, column)``; identity for translations, a Householder basis of
    ``vec(U_i)^⊥`` for rotations (2r - 1 columns, the last one zero: a padding)."""
    r = U.shape[1]
    w = 2 * r
    n_t = rel.n_poses + rel.n_landmarks
    out = np.zeros((n_t + rel.n_poses, w, w))
    out[:n_t] = np.eye(w)
    a = U[rel.rotation_rows].reshape(rel.n_poses, w)
    sign = np.where(a[:, 0] >= 0, 1.0, -1.0)
    v = a.copy()
    v[:, 0] += sign  # Householder vector of a -> -sign e1
    v /= np.linalg.norm(v, axis=1)[:, None]
    H = np.eye(w)[None] - 2.0 * v[:, :, None] * v[:, None, :]
    out[n_t:, :, : w - 1] = H[:, :, 1:]  # orthonormal, orthogonal to a
    return out.reshape(-1, 2, r, w)


class _Hessian:
    """``Bᵀ (S ⊗ I_r) B`` as a CSC matrix without the rotations' padding columns and pose
    0's translation (the translation gauge: a linear one, so fixing it changes no step;
    the rotation gauge is left to the damping, since fixing a heading makes the search
    turn the whole map about pose 0 instead of meeting it halfway); its
    pattern (from the block structure of ``M``) and the map from block entries to CSC
    entries are computed once per rank, so that each step only refills the values."""

    def __init__(self, blocks: _Blocks, w: int) -> None:
        self.blocks, self.w = blocks, w
        n = blocks.n_blocks * w
        codes = np.arange(1, len(blocks.rows) * w * w + 1, dtype=float).reshape(-1, w, w)
        bsr = scipy.sparse.bsr_array((codes, blocks.indices, blocks.indptr), shape=(n, n))
        pad = (blocks.first_rot + np.arange(blocks.n_blocks - blocks.first_rot)) * w + w - 1
        gauge = np.arange(w)  # pose 0's translation: the translation gauge
        keep = np.setdiff1d(np.arange(n), np.concatenate([pad, gauge]))
        csc = scipy.sparse.csc_array(bsr.tocsc()[keep][:, keep])
        self.map = csc.data.astype(np.int64) - 1
        self.keep = keep
        self.matrix = csc

    def __call__(self, S_data: np.ndarray, B: np.ndarray) -> scipy.sparse.csc_array:
        """The Hessian at basis ``B`` for the blocks ``S_data`` of ``S``."""
        b = self.blocks
        w = self.w
        flat = B.reshape(len(B), 2, w * w // 2)  # (a, (r, i)) per variable
        T = np.matmul(S_data, flat[b.indices]).reshape(-1, w, w)  # ((a, r), j)
        H = np.matmul(np.swapaxes(B.reshape(len(B), w, w)[b.rows], 1, 2), T)
        out = self.matrix.copy()
        out.data = H.reshape(-1)[self.map]
        return out


def _gauge_curvature(
    rel: Relaxation, U: np.ndarray, B: np.ndarray, H: scipy.sparse.csc_array, keep: np.ndarray
) -> float:
    """``vᵀ H v / vᵀ v`` for the rank-1 rotation gauge ``v``: every translation turned about
    pose 0 (``J (p - p_0)``), every heading by the same angle (``J u_i`` in its basis)."""
    x = U[:, 0]
    n_t = rel.n_poses + rel.n_landmarks
    p = x[: 2 * n_t].reshape(-1, 2) - x[0:2]
    u = x[rel.rotation_rows].reshape(-1, 2)
    full = np.zeros(rel.n_rows)
    full[: 2 * n_t] = np.column_stack([-p[:, 1], p[:, 0]]).ravel()
    Ju = np.column_stack([-u[:, 1], u[:, 0]])
    full[2 * n_t :: 2] = np.sum(B[n_t:, :, 0, 0] * Ju, axis=1)
    v = full[keep]
    return float(v @ (H @ v) / (v @ v))


def _extrapolate(
    rel: Relaxation, U: np.ndarray, xi: np.ndarray, trial: np.ndarray, cost: float
) -> tuple[np.ndarray, float]:
    """``R(U + 2^k xi)`` for the largest ``k <= MAX_EXTRAPOLATIONS`` up to which each
    doubling lowered the cost: near a saddle the damped step follows negative curvature,
    along which the cost keeps falling well past the damped length."""
    alpha = 1.0
    for _ in range(MAX_EXTRAPOLATIONS):
        alpha *= 2.0
        further = normalize(rel, U + alpha * xi)
        value = rel.cost(further)
        if not value < cost:
            break
        trial, cost = further, value
    return trial, cost


def descend(rel: Relaxation, U: np.ndarray, *, max_steps: int = MAX_STEPS) -> Stationary:
    """Riemannian Newton-Levenberg from ``U (2N, r)`` to a stationary point."""
    blocks = _Blocks(rel)
    U = normalize(rel, U)
    r = U.shape[1]
    w = 2 * r
    hessian = _Hessian(blocks, w)
    cost = rel.cost(U)
    scale = float(rel.M.diagonal().max())
    mu_floor = base_floor = 1e3 * EPS * scale
    mu, nu = mu_floor, 2.0
    steps, converged, chol = 0, False, None
    while steps < max_steps:
        MU = rel.M @ U
        lam = multipliers(rel, U, MU)
        S_data = blocks.data.copy()
        S_data[blocks.diag_rot] -= lam[blocks.diag_rot_var, None, None] * np.eye(2)
        SU = MU.copy()
        SU[rel.rotation_rows] -= np.repeat(lam, 2)[:, None] * U[rel.rotation_rows]
        B = _basis(rel, U)
        g = np.einsum("kari,kar->ki", B, SU.reshape(-1, 2, r)).ravel()[hessian.keep]
        H = hessian(S_data, B)
        if chol is None:
            chol = Cholesky(H)
        if r == 1 and steps == 0:
            mu = max(mu, -2.0 * _gauge_curvature(rel, U, B, H, hessian.keep))
        accepted = False
        while mu < MAX_DAMPING * scale:
            if not chol.refactor(mu, H):  # not positive definite: damp more
                mu_floor = max(mu, mu_floor)
                mu = 10.0 * mu_floor
                continue
            d = -chol.solve(g)
            predicted = -(2.0 * g @ d + d @ (H @ d))
            if predicted <= 4.0 * EPS * cost * np.sqrt(len(g)):
                converged = True
                break
            full = np.zeros(blocks.n_blocks * w)
            full[hessian.keep] = d
            xi = np.einsum("kari,ki->kar", B, full.reshape(-1, w)).reshape(U.shape)
            trial = normalize(rel, U + xi)
            new = rel.cost(trial)
            rho = (cost - new) / predicted
            if rho > GAIN:
                if rho > 0.75:  # the model holds: go on along d while the cost falls
                    trial, new = _extrapolate(rel, U, xi, trial, new)
                U, cost, accepted = trial, new, True
                mu_floor = max(mu_floor / 3.0, base_floor)
                mu = max(mu * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3), mu_floor)
                nu = 2.0
                break
            mu, nu = mu * nu, nu * 2.0
        if converged or not accepted:
            break
        steps += 1
    SU = certificate_matrix(rel, multipliers(rel, U)) @ U
    return Stationary(U, cost, float(np.linalg.norm(SU)), steps, converged)
