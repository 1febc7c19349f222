"""Marginal covariances: 2×2 blocks of ``(AᵀA)⁻¹`` from one sparse factorization.

At the solution the information matrix is ``H = AᵀA`` (whitened, so ``Σ_x = H⁻¹``). The
marginal covariance of variable ``v`` (columns ``c, c+1``) is the 2×2 diagonal block of
``H⁻¹``, obtained without ever forming ``H⁻¹``::

    P H Pᵀ = L D Lᵀ               one sparse factorization (CHOLMOD simplicial, AMD)
    H X = E                       E = the 2 unit columns of each wanted variable, in batches
    Σ_v = X[c:c+2, k:k+2]         the block of variable v (k its column in E)

Cost: two sparse triangular solves per wanted column; memory ``N × 2 batch`` doubles,
never ``N × N``. Without scikit-sparse the factorization is SuperLU's (MMD on AᵀA + (AᵀA)ᵀ,
symmetric mode), several times slower on the course files.

Reference: CMU 16-833 "Linear and Nonlinear SLAM Solvers" (Σ = (AᵀA)⁻¹ for whitened A);
GTSAM ``Marginals`` computes the same blocks from its Bayes tree (`compare.checks.marginals`
sets the two side by side).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from ..schema.layout import StateLayout
from ..schema.results import MarginalBlocks, marginal_ids

BATCH_VARIABLES = 256
"""Variables whose marginal blocks are solved for at once: 512 right-hand sides of N
doubles (4.5 MB on course ``2d_linear``), enough to amortize the per-call overhead."""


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
    pose_ids = marginal_ids(poses, layout.n_poses, "pose")
    landmark_ids = marginal_ids(landmarks, layout.n_landmarks, "landmark")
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
        solve = _inverse_solver((A.T @ A).tocsc())
        for start in range(0, first_cols.size, batch):
            blocks[start : start + batch] = _diagonal_blocks(
                solve, A.shape[1], first_cols[start : start + batch]
            )
    blocks = 0.5 * (blocks + blocks.transpose(0, 2, 1))
    n_p = pose_ids.size
    return MarginalBlocks(pose_ids, blocks[:n_p], landmark_ids, blocks[n_p:])


def _inverse_solver(H: scipy.sparse.csc_array) -> Callable[[np.ndarray], np.ndarray]:
    """``E -> H⁻¹ E`` for a dense (N, k) ``E``: CHOLMOD's LDLᵀ when scikit-sparse is
    installed, SuperLU's LU otherwise.

    Raises
    ------
    ValueError
        ``H`` is not positive definite (singular or indefinite in double precision).
    """
    try:
        cholmod = importlib.import_module("sksparse.cholmod")
    except (ImportError, OSError):  # OSError: a missing libcholmod behind the module
        lu = scipy.sparse.linalg.splu(
            H, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
        )
        return lu.solve
    try:
        factor = cholmod.cholesky(H, mode="simplicial", ordering_method="amd")
    except cholmod.CholmodError as exc:
        raise ValueError(f"AᵀA is not positive definite: {exc}") from None
    d = factor.D()
    if not np.all(d > 0.0):
        raise ValueError(
            f"AᵀA is not positive definite: LDLᵀ pivot {float(d.min()):.3e} at column "
            f"{int(np.argmin(d))} of the AMD order"
        )
    return factor


def _diagonal_blocks(
    solve: Callable[[np.ndarray], np.ndarray], n: int, first_cols: np.ndarray
) -> np.ndarray:
    """The 2×2 blocks of H⁻¹ at ``(c, c)`` for each first column ``c``; shape (k, 2, 2)."""
    k = first_cols.size
    cols = (first_cols[:, None] + np.arange(2)[None, :]).ravel()  # (2k,)
    rhs = np.zeros((n, 2 * k), order="F")
    rhs[cols, np.arange(2 * k)] = 1.0
    X = np.asarray(solve(rhs))[cols]  # (2k, 2k): rows and columns of the wanted variables
    return np.einsum("iaib->iab", X.reshape(k, 2, k, 2))
