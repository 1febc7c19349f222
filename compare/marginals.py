"""Marginal covariances: native's 2×2 blocks from a sparse factorization vs GTSAM's.

At the solution the information matrix is ``H = AᵀA`` (whitened, so ``Σ_x = H⁻¹``). The
marginal covariance of variable ``v`` (columns ``c, c+1``) is the 2×2 diagonal block of
``H⁻¹``, obtained without ever forming ``H⁻¹``::

    H = P_r⁻¹ L U P_c⁻¹           one sparse factorization (SuperLU, MMD on AᵀA + (AᵀA)ᵀ)
    H X = E                       E = the 2 unit columns of each wanted variable, in batches
    Σ_v = X[c:c+2, k:k+2]         the block of variable v (k its column in E)

Cost: two triangular solves per wanted column; memory ``N × 2 batch`` doubles, never
``N × N``.

Reference: CMU 16-833 "Linear and Nonlinear SLAM Solvers" (Σ = (AᵀA)⁻¹ for whitened A);
GTSAM ``Marginals`` computes the same blocks from its Bayes tree.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from native.dataset import StateLayout

from .agreement import Check, Criterion
from .tolerances import Tolerances

BATCH_VARIABLES = 256
"""Variables whose marginal blocks are solved for at once: 512 right-hand sides of N
doubles (4.5 MB on course ``2d_linear``), enough to amortize SuperLU's per-call overhead."""

SCALE_FLOOR = 1e-300
"""Guards the relative error of an all-zero block against 0/0."""


@dataclass(frozen=True)
class MarginalBlocks:
    """2×2 marginal covariance blocks of chosen poses and landmarks (the same fields as
    `slam_gtsam.MarginalBlocks`, so either side's blocks go into `compare_marginals`)."""

    pose_ids: np.ndarray
    """Pose indices, int64, shape (p,)."""
    poses: np.ndarray
    """Covariance of each pose in `pose_ids`, shape (p, 2, 2) [m²]."""
    landmark_ids: np.ndarray
    """Landmark indices (within the dataset), int64, shape (q,)."""
    landmarks: np.ndarray
    """Covariance of each landmark in `landmark_ids`, shape (q, 2, 2) [m²]."""

    def __post_init__(self) -> None:
        p, q = len(self.pose_ids), len(self.landmark_ids)
        assert np.shape(self.poses) == (p, 2, 2), np.shape(self.poses)
        assert np.shape(self.landmarks) == (q, 2, 2), np.shape(self.landmarks)


def chosen_variables(
    layout: StateLayout,
    poses: Sequence[int] | np.ndarray | None = None,
    landmarks: Sequence[int] | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(pose_ids, landmark_ids)`` as int64 arrays; None means all of that kind.

    Raises
    ------
    ValueError
        An index out of range (one line).
    """
    pose_ids = _ids(poses, layout.n_poses, "pose")
    landmark_ids = _ids(landmarks, layout.n_landmarks, "landmark")
    return pose_ids, landmark_ids


def native_marginals(
    A: scipy.sparse.sparray,
    layout: StateLayout,
    poses: Sequence[int] | np.ndarray | None = None,
    landmarks: Sequence[int] | np.ndarray | None = None,
    *,
    batch: int = BATCH_VARIABLES,
) -> MarginalBlocks:
    """Marginal 2×2 covariance blocks of ``(AᵀA)⁻¹`` for chosen variables.

    Parameters
    ----------
    A : scipy sparse array, shape (M, N)
        Whitened Jacobian at the solution (native's ``A``; for the linear model the
        system itself).
    layout : StateLayout
        Column layout; ``N == layout.n_cols``.
    poses, landmarks : sequence of int, optional
        Which variables; None means all of that kind, ``[]`` none.
    batch : int
        Variables per batch of solves (see `BATCH_VARIABLES`).

    Returns
    -------
    MarginalBlocks
    """
    assert A.shape[1] == layout.n_cols, (A.shape, layout.n_cols)
    pose_ids, landmark_ids = chosen_variables(layout, poses, landmarks)
    first_cols = np.concatenate(
        [layout.pose_columns(pose_ids), layout.landmark_columns(landmark_ids)]
    )
    blocks = np.empty((first_cols.size, 2, 2))
    if first_cols.size:
        A = scipy.sparse.csr_array(A)
        H = (A.T @ A).tocsc()
        lu = scipy.sparse.linalg.splu(
            H, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
        )
        for start in range(0, first_cols.size, batch):
            blocks[start : start + batch] = _diagonal_blocks(lu, first_cols[start : start + batch])
    blocks = 0.5 * (blocks + blocks.transpose(0, 2, 1))
    n_p = pose_ids.size
    return MarginalBlocks(pose_ids, blocks[:n_p], landmark_ids, blocks[n_p:])


def _diagonal_blocks(lu: Any, first_cols: np.ndarray) -> np.ndarray:
    """The 2×2 blocks of H⁻¹ at ``(c, c)`` for each first column ``c``; shape (k, 2, 2)."""
    k = first_cols.size
    cols = (first_cols[:, None] + np.arange(2)[None, :]).ravel()  # (2k,)
    rhs = np.zeros((lu.shape[0], 2 * k))
    rhs[cols, np.arange(2 * k)] = 1.0
    X = lu.solve(rhs)[cols]  # (2k, 2k): rows and columns of the wanted variables
    return np.einsum("iaib->iab", X.reshape(k, 2, k, 2))


@dataclass(frozen=True)
class BlockMismatch:
    """One variable whose marginal blocks differ."""

    kind: str
    """``pose`` or ``landmark``."""
    index: int
    """The variable's index within its kind."""
    relative_error: float
    """``max |Σ_a - Σ_b| / max |Σ_b|`` over the block."""
    block_a: np.ndarray
    """The first side's block (native), shape (2, 2) [m²]."""
    block_b: np.ndarray
    """The reference's block (GTSAM), shape (2, 2) [m²]."""

    def describe(self) -> str:
        """One line with both blocks."""
        return (
            f"{self.kind} {self.index}: relative error {self.relative_error:.2e}; "
            f"a {np.array2string(self.block_a, precision=6)} "
            f"b {np.array2string(self.block_b, precision=6)}"
        ).replace("\n", "")


@dataclass(frozen=True)
class MarginalCheck(Check):
    """Agreement of two sets of marginal blocks of the same variables."""

    a_label: str
    """What the first side is (``native``)."""
    b_label: str
    """What the reference is (``gtsam``)."""
    criteria: tuple[Criterion, ...]
    """Pose blocks, landmark blocks."""
    mismatches: tuple[BlockMismatch, ...]
    """The first variables (poses first, then landmarks) beyond tolerance, in index order."""
    n_mismatched: int
    """How many variables are beyond tolerance in all."""

    def pretty_str(self) -> str:
        """A readable table, then the first mismatching blocks."""
        lines = self._header(f"DISAGREE ({self.n_mismatched} blocks)", "marginals")
        lines += [f"  {m.describe()}" for m in self.mismatches]
        return "\n".join(lines)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            **self._json_head(),
            "n_mismatched": self.n_mismatched,
            "mismatches": [
                {
                    "kind": m.kind,
                    "index": m.index,
                    "relative_error": float(m.relative_error),
                    "block_a": m.block_a.tolist(),
                    "block_b": m.block_b.tolist(),
                }
                for m in self.mismatches
            ],
        }


def compare_marginals(
    a: Any,
    b: Any,
    tol: Tolerances | None = None,
    *,
    labels: tuple[str, str] = ("native", "gtsam"),
    max_listed: int = 5,
) -> MarginalCheck:
    """Compare marginal blocks block by block, relative to each reference block's largest entry.

    Parameters
    ----------
    a, b : MarginalBlocks or slam_gtsam.MarginalBlocks
        Blocks of the same variables (``pose_ids``, ``poses``, ``landmark_ids``,
        ``landmarks``); ``b`` is the reference.
    tol : Tolerances, optional
        Uses ``marginal_rel``.
    labels : (str, str)
        Names of the two sides for the table.
    max_listed : int
        How many mismatching blocks to keep.

    Returns
    -------
    MarginalCheck

    Raises
    ------
    ValueError
        When the two sets are not of the same variables.
    """
    tol = Tolerances() if tol is None else tol
    if not (
        np.array_equal(a.pose_ids, b.pose_ids) and np.array_equal(a.landmark_ids, b.landmark_ids)
    ):
        raise ValueError("marginal blocks of different variables cannot be compared")
    criteria = []
    mismatches: list[BlockMismatch] = []
    n_bad = 0
    for kind, ids, blocks_a, blocks_b in (
        ("pose", a.pose_ids, a.poses, b.poses),
        ("landmark", a.landmark_ids, a.landmarks, b.landmarks),
    ):
        rel = block_relative_error(blocks_a, blocks_b)
        if rel.size == 0:
            criteria.append(Criterion(f"{kind} marginals", 0.0, tol.marginal_rel, "", "none"))
            continue
        worst = int(np.flatnonzero(np.isnan(rel))[0]) if np.isnan(rel).any() else int(rel.argmax())
        bad = np.flatnonzero(~(rel <= tol.marginal_rel))
        n_bad += bad.size
        criteria.append(
            Criterion(
                f"{kind} marginals",
                float(rel[worst]),
                tol.marginal_rel,
                "",
                f"relative, worst {kind} {int(ids[worst])} of {ids.size} compared; "
                f"{bad.size} beyond tolerance",
            )
        )
        for i in bad[: max(0, max_listed - len(mismatches))]:
            mismatches.append(
                BlockMismatch(
                    kind, int(ids[i]), float(rel[i]), blocks_a[i].copy(), blocks_b[i].copy()
                )
            )
    return MarginalCheck(labels[0], labels[1], tuple(criteria), tuple(mismatches), n_bad)


def block_relative_error(blocks_a: np.ndarray, blocks_b: np.ndarray) -> np.ndarray:
    """``max |a - b| / max |b|`` per block; shape (k,) for (k, 2, 2) inputs. NaN stays NaN."""
    diff = np.abs(blocks_a - blocks_b).max(axis=(1, 2))
    scale = np.maximum(np.abs(blocks_b).max(axis=(1, 2)), SCALE_FLOOR)
    return diff / scale


def _ids(requested: Sequence[int] | np.ndarray | None, n: int, what: str) -> np.ndarray:
    if requested is None:
        return np.arange(n, dtype=np.int64)
    ids = np.asarray(requested, dtype=np.int64).reshape(-1)
    bad = (ids < 0) | (ids >= n)
    if bad.any():
        raise ValueError(f"{what} {int(ids[bad][0])} out of range [0, {n})")
    return ids
