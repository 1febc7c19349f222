"""The relaxed cost of a planar graph: SE-Sync's chordal objective over unit vectors.

A heading ``theta_i`` is the unit vector ``u_i = (cos theta_i, sin theta_i)``; a relative
pose ``(t_ij, theta_ij)`` from pose i to pose j and a landmark seen at ``z_ik`` in the frame
of pose i give the residuals, all linear in the stacked ``x = [p; l; u]``::

    rotation     sqrt(kappa_ij) (u_j - R(theta_ij) u_i)
    translation  sqrt(tau_ij)   (p_j - p_i - T(t_ij) u_i)        T(v) = [[vx, -vy], [vy, vx]]
    landmark     sqrt(tau_ik)   (l_k - p_i - T(z_ik) u_i)        (T(v) u_i = R(theta_i) v)

    f(x) = ||A x||² = xᵀ M x,   M = AᵀA,   subject to ||u_i|| = 1

The weights are SE-Sync's (its g2o reader): ``tau = 2 / tr(Omega_tt⁻¹)`` from the 2x2
translation block of each information matrix, ``kappa = Omega_thth``. What ``f`` is not:

- **not the geodesic chi2.** ``||u_j - R u_i||² = 2 - 2 cos phi`` for a rotation error
  ``phi``, not ``phi²`` (equal to fourth order; smaller for large errors). SE-Sync's own 2D
  objective ``kappa ||R_j - R_i R_ij||_F²`` is twice ours (``4 - 4 cos phi``); ours matches
  chi2's ``Omega_thth phi²`` at small errors.
- **isotropic translations.** ``tau`` replaces ``Omega_tt`` (exact when it is ``omega I``);
  the cross terms ``Omega_t,theta`` are dropped.
- **not GTSAM's Logmap.** ``BetweenFactorPose2``'s translation error is ``V(phi)⁻¹`` of
  g2o's; both agree with ``f``'s to first order in ``phi``.
- **no gauge prior:** the relaxation has the gauge freedom (translations, one rotation).

So a certificate speaks of ``f``'s global optimum; the point it certifies is then refined
in the exact chi2 (`compare.certify.certify`). Bearing-range factors have no such form (the
range is not linear in ``p``, ``l`` and ``u``): `not_applicable` names them.

The lifted (Burer-Monteiro) problem at rank ``r`` replaces ``x`` by ``U (2N, r)``: each
variable a 2 x r block, each rotation block of unit Frobenius norm, ``f(U) = tr(Uᵀ M U)``.
``r = 1`` is the original problem.

Reference: Rosen, Carlone, Bandeira, Leonard, *SE-Sync* (IJRR 2019), eqs. (10)-(20) and its
``read_g2o_file``; Fan, Wang, Rosen, Leonard, Wang, *CPL-SLAM* (IROS 2020): the planar
pose-landmark problem as a quadratic in unit complex numbers, which is this one.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse

from native.schema.pose_graph import PoseGraph


@dataclass(frozen=True, eq=False)
class Relaxation:
    """The data matrix of the relaxed cost, and its variable layout.

    Rows of ``x`` (and of ``U``): 2 per variable, translations of the ``n`` poses first,
    then the ``m`` landmarks, then the ``n`` rotations.
    """

    n_poses: int
    """``n``."""
    n_landmarks: int
    """``m``."""
    A: scipy.sparse.csr_array
    """Whitened residual matrix, shape (2 (n_relative_pose x 2 + n_landmark_xy), 2N)."""
    M: scipy.sparse.csc_array
    """``AᵀA``, shape (2N, 2N), ``N = 2n + m``."""

    @cached_property
    def gram_bound(self) -> float:
        """``|| |A|ᵀ|A| ||_inf``: the largest row sum of ``|A|ᵀ|A|``, which bounds ``|M|``'s
        spectral norm and, times ``gamma_k``, the rounding of forming ``M`` (once per graph)."""
        absA = abs(self.A)
        return float(np.max(absA.T @ (absA @ np.ones(absA.shape[1]))))

    @property
    def n_rows(self) -> int:
        """``2N``: rows of ``x``."""
        return 2 * (2 * self.n_poses + self.n_landmarks)

    @property
    def rotation_rows(self) -> slice:
        """The rows of the rotation unit vectors."""
        return slice(2 * (self.n_poses + self.n_landmarks), self.n_rows)

    @property
    def translation_rows(self) -> slice:
        """The rows of the pose translations and landmarks."""
        return slice(0, 2 * (self.n_poses + self.n_landmarks))

    def lift(self, poses: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
        """``x (2N, 1)`` of an estimate: poses (n, 3) [m, m, rad], landmarks (m, 2) [m]."""
        poses = np.asarray(poses, dtype=float).reshape(self.n_poses, 3)
        landmarks = np.asarray(landmarks, dtype=float).reshape(self.n_landmarks, 2)
        u = np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])
        x = np.concatenate([poses[:, :2].ravel(), landmarks.ravel(), u.ravel()])
        return x[:, None]

    def cost(self, U: np.ndarray) -> float:
        """``f(U) = ||A U||_F²``."""
        R = self.A @ U
        return float(np.sum(R * R))

    def poses_of(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Poses (n, 3) and landmarks (m, 2) of a rank-1 point ``x (2N,)`` (headings from
        the rotation vectors, ``atan2``; their norms are not used)."""
        x = np.asarray(x, dtype=float).reshape(-1)
        n, m = self.n_poses, self.n_landmarks
        p = x[: 2 * n].reshape(n, 2)
        lm = x[2 * n : 2 * (n + m)].reshape(m, 2)
        u = x[self.rotation_rows].reshape(n, 2)
        return np.column_stack([p, np.arctan2(u[:, 1], u[:, 0])]), lm.copy()


def not_applicable(graph: PoseGraph) -> str | None:
    """Why ``graph`` has no relaxation here (one line), or None."""
    if graph.bearing_range.size:
        return (
            f"{graph.bearing_range.size} bearing-range factor(s): the range |l - p| is not "
            "linear in the translations, so they have no SE-Sync-style relaxation (its "
            "certificate covers relative-pose and landmark-in-frame factors)"
        )
    if graph.n_poses < 2 or graph.relative_pose.size == 0:
        return "no relative-pose factor: nothing to certify"
    return None


def tau_weights(information: np.ndarray) -> np.ndarray:
    """SE-Sync's isotropic translation weight ``2 / tr(Omega_tt⁻¹)`` per factor, shape (k,)."""
    tt = np.asarray(information, dtype=float)[:, :2, :2]
    return 2.0 / np.trace(np.linalg.inv(tt), axis1=1, axis2=2)


def _blocks(
    rows: np.ndarray, cols: np.ndarray, blocks: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """COO triplets of 2x2 ``blocks (k, 2, 2)`` at row/column offsets ``rows``/``cols (k,)``."""
    a = np.arange(2)
    r = (rows[:, None, None] + a[None, :, None]) + 0 * a[None, None, :]
    c = (cols[:, None, None] + a[None, None, :]) + 0 * a[None, :, None]
    return r.ravel(), c.ravel(), blocks.ravel()


def relaxation(graph: PoseGraph) -> Relaxation:
    """The relaxed cost of ``graph`` (relative-pose and landmark-in-frame factors).

    Raises ValueError when `not_applicable` has a reason.
    """
    reason = not_applicable(graph)
    if reason is not None:
        raise ValueError(reason)
    n, m = graph.n_poses, graph.n_landmarks
    rot0, lm0 = 2 * (n + m), 2 * n
    rp, xy = graph.relative_pose, graph.landmark_xy
    k, q = rp.size, xy.size
    eye = np.broadcast_to(np.eye(2), (max(k, q), 2, 2))
    kappa = np.sqrt(rp.information[:, 2, 2])[:, None, None]
    tau = np.sqrt(tau_weights(rp.information))[:, None, None]
    c, s = np.cos(rp.z[:, 2]), np.sin(rp.z[:, 2])
    Rz = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    rows_rot = 4 * np.arange(k)
    rows_tr = rows_rot + 2
    parts = [
        _blocks(rows_rot, rot0 + 2 * rp.j, kappa * eye[:k]),
        _blocks(rows_rot, rot0 + 2 * rp.i, -kappa * Rz),
        _blocks(rows_tr, 2 * rp.j, tau * eye[:k]),
        _blocks(rows_tr, 2 * rp.i, -tau * eye[:k]),
        _blocks(rows_tr, rot0 + 2 * rp.i, -tau * _T(rp.z[:, :2])),
    ]
    if q:
        tau_l = np.sqrt(tau_weights(xy.information))[:, None, None]
        rows_l = 4 * k + 2 * np.arange(q)
        parts += [
            _blocks(rows_l, lm0 + 2 * xy.j, tau_l * eye[:q]),
            _blocks(rows_l, 2 * xy.i, -tau_l * eye[:q]),
            _blocks(rows_l, rot0 + 2 * xy.i, -tau_l * _T(xy.z)),
        ]
    r, cidx, v = (np.concatenate(t) for t in zip(*parts, strict=True))
    n_cols = 2 * (2 * n + m)
    A = scipy.sparse.coo_array((v, (r, cidx)), shape=(4 * k + 2 * q, n_cols)).tocsr()
    M = scipy.sparse.csc_array(A.T @ A)
    M = scipy.sparse.csc_array((M + M.T) * 0.5)
    return Relaxation(n_poses=n, n_landmarks=m, A=A, M=M)


def _T(v: np.ndarray) -> np.ndarray:
    """``T(v) = [[vx, -vy], [vy, vx]]`` per row of ``v (k, 2)``: ``T(v) u = R(theta) v``."""
    vx, vy = v[:, 0], v[:, 1]
    return np.stack([np.stack([vx, -vy], -1), np.stack([vy, vx], -1)], -2)
