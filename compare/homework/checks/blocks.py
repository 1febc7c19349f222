"""Per-measurement comparison of a student's ``(A, b)`` with the reference linearization.

Measurement ``k`` of the course's row order owns rows ``2k, 2k+1`` (prior first, then the
odometry, then the observations in file order). For each ``k`` the student's rows are cut
at the reference factor's columns and compared through the information blocks::

    G_k = A_kᵀ A_k   (4, 4)        g_k = A_kᵀ b_k   (4,)

which do not depend on the whitening square root (the course's symmetric Σ^{-1/2} and
GTSAM's Cholesky factor give different rows but the same G_k, g_k). Entries of the
student's rows outside the reference columns are "stray": they would add to ``A_kᵀ A_k``
elsewhere, so they count as error too.

Everything here is vectorized over measurements (one pass over the student's COO triplets).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..tolerances import BLOCK_RTOL

KINDS: tuple[str, ...] = ("prior", "odometry", "observation")
"""Measurement kinds in the course's row order."""


@dataclass(frozen=True)
class FactorTable:
    """The reference linearization, one 2-row factor per measurement, in course row order."""

    kind: np.ndarray
    """Kind of each measurement, ``'prior' | 'odometry' | 'observation'``, shape (n,)."""
    index: np.ndarray
    """Index within its kind (odometry t, observation k), int64, shape (n,)."""
    pose_id: np.ndarray
    """Pose the factor involves first (pose 0, pose t, the observing pose), shape (n,)."""
    other_id: np.ndarray
    """Second variable: pose t+1 (odometry), landmark j (observation), -1 (prior)."""
    columns: np.ndarray
    """State columns of the Jacobian's 4 columns, int64, shape (n, 4); -1 pads the prior."""
    jacobians: np.ndarray
    """Whitened Jacobian blocks, shape (n, 2, 4) (zeros in padded columns)."""
    rhs: np.ndarray
    """Whitened right-hand side ``W (z - h(x))``, shape (n, 2)."""
    H: np.ndarray
    """Unwhitened measurement Jacobians ``∂h/∂(v1, v2)``, shape (n, 2, 4), for diagnoses."""
    error: np.ndarray
    """Unwhitened residuals ``z - h(x)`` (bearing wrapped), shape (n, 2), for diagnoses."""
    raw_error: np.ndarray
    """Unwhitened residuals with the bearing *not* wrapped, shape (n, 2)."""

    @property
    def n(self) -> int:
        """Number of measurements (= rows / 2)."""
        return int(self.kind.shape[0])

    @property
    def gram(self) -> np.ndarray:
        """``JᵀJ`` per measurement, shape (n, 4, 4)."""
        return np.einsum("kri,krj->kij", self.jacobians, self.jacobians)

    @property
    def grad(self) -> np.ndarray:
        """``Jᵀ r`` per measurement, shape (n, 4)."""
        return np.einsum("kri,kr->ki", self.jacobians, self.rhs)

    def mask(self, kind: str) -> np.ndarray:
        """Boolean mask of one kind."""
        return self.kind == kind

    def describe(self, k: int) -> str:
        """``odometry 3 (poses 3→4)``, ``observation 17 (pose 5 → landmark 2)``, ``prior``."""
        kind = str(self.kind[k])
        if kind == "prior":
            return "prior (pose 0)"
        if kind == "odometry":
            return f"odometry {self.index[k]} (poses {self.pose_id[k]}→{self.other_id[k]})"
        return f"observation {self.index[k]} (pose {self.pose_id[k]} → landmark {self.other_id[k]})"


@dataclass(frozen=True)
class StudentRows:
    """A student's matrix as COO triplets with its ``b``, ready for repeated cuts."""

    row: np.ndarray
    """Row of each stored entry (duplicates summed), int64."""
    col: np.ndarray
    """Column of each entry, int64."""
    val: np.ndarray
    """Value of each entry."""
    b: np.ndarray
    """The student's ``b`` as a flat float vector (padded with zeros to the reference rows)."""
    shape: tuple[int, int]
    """Shape of the student's ``A``."""

    @classmethod
    def from_system(cls, A: object, b: np.ndarray, n_rows: int) -> StudentRows:
        """Canonical COO of ``A`` (explicit zeros dropped); ``b`` flattened and padded or cut
        to ``n_rows``."""
        coo = sp.coo_array(sp.csr_array(A))
        coo.sum_duplicates()
        keep = coo.data != 0
        bb = np.zeros(n_rows)
        flat = np.asarray(b, dtype=float).reshape(-1)
        bb[: min(n_rows, flat.size)] = flat[:n_rows]
        return cls(
            row=coo.row[keep].astype(np.int64),
            col=coo.col[keep].astype(np.int64),
            val=coo.data[keep].astype(float),
            b=bb,
            shape=(int(coo.shape[0]), int(coo.shape[1])),
        )

    def pair_entries(self, n_pairs: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Entries of row pairs ``0..n_pairs-1``: (pair, row within pair, column, value)."""
        inside = self.row < 2 * n_pairs
        r = self.row[inside]
        return r // 2, r % 2, self.col[inside], self.val[inside]


@dataclass(frozen=True)
class Cut:
    """Student rows of some row pairs cut at some factors' columns."""

    sub: np.ndarray
    """Student entries at the factor's columns, shape (m, 2, 4)."""
    rhs: np.ndarray
    """Student ``b`` of the row pair, shape (m, 2)."""
    stray_energy: np.ndarray
    """Σ v² of the row pair's entries outside the factor's columns, shape (m,)."""
    stray_grad: np.ndarray
    """‖Σ v b‖ contribution of those entries to Aᵀb, shape (m,)."""
    stray_count: np.ndarray
    """Number of those entries, int64, shape (m,)."""

    @property
    def gram(self) -> np.ndarray:
        """``A_kᵀ A_k`` restricted to the factor's columns, shape (m, 4, 4)."""
        return np.einsum("kri,krj->kij", self.sub, self.sub)

    @property
    def grad(self) -> np.ndarray:
        """``A_kᵀ b_k`` restricted to the factor's columns, shape (m, 4)."""
        return np.einsum("kri,kr->ki", self.sub, self.rhs)

    @property
    def empty(self) -> np.ndarray:
        """Row pairs with no entry at all and zero ``b``, shape (m,)."""
        return (
            ~self.sub.reshape(len(self.sub), -1).any(axis=1)
            & (self.stray_energy == 0)
            & ~self.rhs.any(axis=1)
        )


def cut(student: StudentRows, pairs: np.ndarray, columns: np.ndarray) -> Cut:
    """Cut student row pairs ``pairs`` (m,) at ``columns`` (m, 4) (-1 = no column).

    Several requests may name the same row pair (each gets its own cut).
    """
    pairs = np.asarray(pairs, dtype=np.int64)
    m = pairs.size
    sub = np.zeros((m, 2, 4))
    stray = np.zeros(m)
    stray_g2 = np.zeros(m)
    stray_n = np.zeros(m, dtype=np.int64)
    rhs = np.zeros((m, 2))
    valid = (pairs >= 0) & (2 * pairs + 1 < student.b.size)
    rhs[valid] = student.b[2 * pairs[valid, None] + np.arange(2)]
    if m == 0:
        return Cut(sub, rhs, stray, stray, stray_n)
    # Map every student entry to the requests that name its row pair.
    order = np.argsort(pairs, kind="stable")
    sorted_pairs = pairs[order]
    ent_pair = student.row // 2
    lo = np.searchsorted(sorted_pairs, ent_pair, side="left")
    hi = np.searchsorted(sorted_pairs, ent_pair, side="right")
    counts = hi - lo
    ent = np.repeat(np.arange(ent_pair.size), counts)
    offs = np.arange(ent.size) - np.repeat(np.cumsum(counts) - counts, counts)
    req = order[np.repeat(lo, counts) + offs]
    r_local = student.row[ent] % 2
    c = student.col[ent]
    v = student.val[ent]
    match = columns[req] == c[:, None]  # (e, 4)
    has = match.any(axis=1)
    lc = match.argmax(axis=1)
    np.add.at(sub, (req[has], r_local[has], lc[has]), v[has])
    np.add.at(stray, req[~has], v[~has] ** 2)
    np.add.at(stray_n, req[~has], 1)
    # Stray entries contribute v * b_row to Aᵀb at their own columns.
    np.add.at(stray_g2, req[~has], (v[~has] * rhs[req[~has], r_local[~has]]) ** 2)
    return Cut(sub, rhs, stray, np.sqrt(stray_g2), stray_n)


@dataclass(frozen=True)
class BlockErrors:
    """Relative errors of every measurement's information blocks."""

    gram: np.ndarray
    """``(‖G_s − G_r‖_F + stray energy) / ‖G_r‖_F``, shape (n,)."""
    grad: np.ndarray
    """``(‖g_s − g_r‖ + stray) / (‖g_r‖ + sqrt(‖G_r‖_F))``: the gradient error in units of a
    one-sigma residual, shape (n,)."""

    @property
    def failed(self) -> np.ndarray:
        """Measurements whose blocks differ beyond `BLOCK_RTOL`, shape (n,)."""
        return ~((self.gram <= BLOCK_RTOL) & (self.grad <= BLOCK_RTOL))

    @property
    def worst(self) -> float:
        """Largest error of either kind (NaN counts as infinite)."""
        both = np.concatenate([self.gram, self.grad])
        if both.size == 0:
            return 0.0
        return float(np.max(np.nan_to_num(both, nan=np.inf)))


def block_errors(
    gram_s: np.ndarray,
    grad_s: np.ndarray,
    gram_r: np.ndarray,
    grad_r: np.ndarray,
    stray_energy: np.ndarray | None = None,
    stray_grad: np.ndarray | None = None,
) -> BlockErrors:
    """Relative errors of student blocks against reference (or hypothesis) blocks."""
    g_norm = np.linalg.norm(gram_r.reshape(len(gram_r), -1), axis=1)
    scale_g = np.where(g_norm > 0, g_norm, 1.0)
    e_gram = np.linalg.norm((gram_s - gram_r).reshape(len(gram_r), -1), axis=1)
    e_grad = np.linalg.norm(grad_s - grad_r, axis=1)
    if stray_energy is not None:
        e_gram = e_gram + stray_energy
    if stray_grad is not None:
        e_grad = e_grad + stray_grad
    scale_b = np.linalg.norm(grad_r, axis=1) + np.sqrt(scale_g)
    return BlockErrors(gram=e_gram / scale_g, grad=e_grad / scale_b)


def compare_factors(student: StudentRows, ref: FactorTable) -> tuple[Cut, BlockErrors]:
    """Cut the student's row pair ``k`` at reference factor ``k``'s columns, for every k."""
    pairs = np.arange(ref.n)
    c = cut(student, pairs, ref.columns)
    errors = block_errors(c.gram, c.grad, ref.gram, ref.grad, c.stray_energy, c.stray_grad)
    return c, errors


def whole_system(student: StudentRows, ref_A: object, ref_b: np.ndarray) -> tuple[float, float]:
    """Relative differences of ``AᵀA`` (Frobenius) and ``Aᵀb`` over the whole system."""
    n = student.shape[1]
    As = sp.coo_array((student.val, (student.row, student.col)), shape=student.shape).tocsr()
    Ar = sp.csr_array(ref_A)
    if Ar.shape[1] != n:
        return float("inf"), float("inf")
    bs = np.zeros(As.shape[0])
    bs[: min(As.shape[0], student.b.size)] = student.b[: As.shape[0]]
    G_s, G_r = (As.T @ As), (Ar.T @ Ar)
    g_s, g_r = As.T @ bs, Ar.T @ np.asarray(ref_b, dtype=float)
    dg = spla.norm(G_s - G_r) / max(spla.norm(G_r), np.finfo(float).tiny)
    scale = np.linalg.norm(g_r) + np.sqrt(spla.norm(G_r))
    return float(dg), float(np.linalg.norm(g_s - g_r) / scale)
