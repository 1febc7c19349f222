"""The fixed sparsity pattern of the normal equations ``A^T A``, computed once per dataset.

Every measurement acts on two variables (a pose and the next pose, or a pose and a
landmark), so ``A^T A`` has a 2x2 block on the diagonal of every variable and two blocks
``(u, v)``, ``(v, u)`` for every measured pair. The pattern depends on the measurement
indices only, never on the linearization point: Gauss-Newton computes it once and refills
only the values, straight from the per-measurement blocks::

    A^T A = sum_k  J_k^T J_k      J_k (2, 4): whitened block of measurement k on (u_k | v_k)
    A^T b = sum_k  J_k^T b_k

Every observation's block is ``J_k = [-L_k | L_k]`` (pose | landmark; ``L_k = W_l`` for the
linear model), so ``J_k^T J_k = [[M_k, -M_k], [-M_k, M_k]]`` with ``M_k = L_k^T L_k``
symmetric: three numbers per observation. They are summed per variable and per
(pose, landmark) pair with a ``bincount`` each, and the sums written to the CSC data array
through positions fixed by the pattern (`ObservationScatter`: no sparse matrix product, no
index sorting, no format checks per iteration, and nothing of size ``16 n_obs``).

The stored pattern is the *full* symmetric one in CSC with sorted row indices: SuperLU
needs both triangles, CHOLMOD reads the lower one. Blocks that a diagonal whitening leaves
structurally zero are stored as explicit zeros (``A^T A``'s 2x2 blocks are dense as soon as
one measurement of the pair has a non-diagonal block).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse

from ..schema.dataset import Dataset, StateLayout
from ..solvers.fixed_pattern import csc_template, on_template
from .linear_system import PriorWeight, Whitening, landmark_jacobian, odometry_jacobian, whitening
from .linearization import WhitenedBlocks


@dataclass(frozen=True, eq=False)
class NormalEquationsPattern:
    """CSC pattern of the symmetric ``A^T A`` of one set of measurement blocks."""

    n_cols: int
    """``N``, the number of state entries (2 per variable)."""
    indptr: np.ndarray
    """CSC column pointers, shape (N + 1,)."""
    indices: np.ndarray
    """CSC row indices, sorted within each column, shape (nnz,)."""
    diagonal: np.ndarray
    """Position in the data array of each diagonal entry ``(c, c)``, shape (N,)."""
    template: scipy.sparse.csc_array
    """The pattern as a CSC array (`native.solvers.fixed_pattern.csc_template`); `matrix`
    copies it with real data."""

    @property
    def nnz(self) -> int:
        """Stored entries of ``A^T A`` (both triangles)."""
        return int(self.indices.size)

    def matrix(self, data: np.ndarray) -> scipy.sparse.csc_array:
        """``A^T A`` as a CSC array holding ``data`` (nnz,) on this pattern.

        `native.solvers.fixed_pattern.on_template`: no scipy checks per iteration.
        """
        assert data.shape == (self.nnz,), data.shape
        return on_template(self.template, data)


@dataclass(frozen=True)
class BlockGroup:
    """Measurements of one kind: a 2x4 block each on variables ``(first | second)``."""

    first: np.ndarray
    """Variable (column // 2) of block columns 0:2, shape (n,), int64."""
    second: np.ndarray
    """Variable of block columns 2:4, shape (n,), int64."""
    mask: np.ndarray
    """Entries (2, 4) that may be non-zero in some block of the kind (bool); the others are
    left out of the pattern, as a sparse product of ``A`` would leave them."""


_ENTRY_HALVES = np.array([2 * (i // 2) + j // 2 for i in range(4) for j in range(4)])
"""For local entry ``4 i + j`` of ``J^T J``, which of the sub-blocks (ff, fs, sf, ss)."""
_ENTRY_R = np.array([i % 2 for i in range(4) for j in range(4)])
"""Row component (x 0, y 1) of local entry ``4 i + j`` within its 2x2 block."""
_ENTRY_A = np.array([j % 2 for i in range(4) for j in range(4)])
"""Column component of local entry ``4 i + j`` within its 2x2 block."""
_ENTRY_RA = 2 * _ENTRY_R + _ENTRY_A
"""Index ``2 r + a`` of local entry ``4 i + j`` in a 2x2 block's row-major entries."""
_ENTRY_POSITION = 4 * _ENTRY_HALVES + _ENTRY_RA
"""For local entry ``4 i + j``, its column in a row of `normal_equations_pattern`'s
``position[blocks]`` (4 blocks x 4 entries ``2 r + a``)."""
DENSE_KEYS_PER_KEY = 16
"""`_unique_inverse` marks a dense table of all possible keys instead of sorting when the
table has at most this many entries per key (plus 2**20): a few passes over the table
beat a sort of the keys (2d_nonlinear: 13k possible keys for 2.1k given). The table is
bool and the ranks come from a binary search: an int64 rank per possible key was a 10 MB
transient on the 10⁴-measurement ladder rung."""


def _unique_inverse(keys: np.ndarray, n_possible: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(keys, return_inverse=True)`` for keys in ``[0, n_possible)``."""
    if n_possible > DENSE_KEYS_PER_KEY * keys.size + 2**20:
        unique, inverse = np.unique(keys, return_inverse=True)
        return unique, inverse.reshape(-1)
    present = np.zeros(n_possible, dtype=bool)  # one byte per possible key, nothing wider
    present[keys] = True
    unique = np.flatnonzero(present)
    return unique, np.searchsorted(unique, keys)


@dataclass(frozen=True, eq=False)
class BlockPlacement:
    """Where the blocks of `normal_equations_pattern`'s groups sit in the CSC data array."""

    position: np.ndarray
    """``position[block, 2 r + a]``: data position of entry ``(r, a)`` of each stored 2x2
    block (rows of the pattern's blocks in CSC order), shape (n_blocks, 4)."""
    blocks: list[np.ndarray]
    """Per group, the blocks ``(ff, fs, sf, ss)`` of each measurement, shape (n, 4): ``fs``
    is block (row ``first``, column ``second``), ``sf`` its transpose."""
    kept: list[np.ndarray]
    """Per group, which of the 16 entries (flat ``4 i + j``) of ``J^T J`` its mask keeps."""
    diagonal_blocks: np.ndarray
    """The diagonal block of each variable, shape (n_vars,)."""

    def entries(self, group: int, nnz: int) -> np.ndarray:
        """Data positions (n, 16) of entry ``(i, j)`` of each block's ``J^T J`` in ``group``;
        masked-out entries point to the spare position ``nnz``."""
        local = self.position[self.blocks[group]].reshape(-1, 16)[:, _ENTRY_POSITION]
        return np.where(self.kept[group], local, nnz)


def normal_equations_pattern(
    layout: StateLayout, groups: list[BlockGroup]
) -> tuple[NormalEquationsPattern, list[np.ndarray]]:
    """The pattern of ``A^T A = sum_k J_k^T J_k`` and where each ``J_k^T J_k`` goes
    (`block_placement`, with each group's entries expanded).

    Returns
    -------
    pattern : NormalEquationsPattern
    entries : list of ndarray of int64, shape (n, 16)
        `BlockPlacement.entries` of each group.
    """
    pattern, placement = block_placement(layout, groups)
    return pattern, [placement.entries(g, pattern.nnz) for g in range(len(groups))]


def block_placement(
    layout: StateLayout, groups: list[BlockGroup]
) -> tuple[NormalEquationsPattern, BlockPlacement]:
    """The pattern of ``A^T A = sum_k J_k^T J_k`` and where each group's blocks go.

    Parameters
    ----------
    layout : StateLayout
        Column order; variable ``v`` owns columns ``2 v, 2 v + 1`` (poses ``0 .. n_poses - 1``,
        then landmarks).
    groups : list of BlockGroup
        The measurement kinds. Every variable also gets its diagonal entries.

    Returns
    -------
    pattern : NormalEquationsPattern
        Exactly the structural pattern of the sparse product ``A^T A`` (plus the diagonal).
    placement : BlockPlacement
        Data positions of every block's entries, and each measurement's blocks (local
        columns ``first.x, first.y, second.x, second.y``).
    """
    n_vars = layout.n_cols // 2
    every = np.arange(n_vars, dtype=np.int64)
    # Blocks (row u, column v) keyed v * n_vars + u: sorted keys are in CSC order.
    keys = [every * n_vars + every]
    for g in groups:
        keys += [g.second * n_vars + g.first, g.first * n_vars + g.second]
    unique, inverse = _unique_inverse(np.concatenate(keys), n_vars * n_vars)
    block_row, block_col = unique % n_vars, unique // n_vars
    diag_block = inverse[:n_vars]
    # Per group, the 4 blocks (ff, fs, sf, ss) of each measurement, shape (n, 4), and
    # which of the 16 entries of J^T J its mask keeps; entry (i, j) is entry
    # (r, a) = (i % 2, j % 2) of the 2x2 block (i // 2, j // 2) of (first | second)^2.
    off, group_blocks, kept = n_vars, [], []
    for g in groups:
        n = g.first.size
        fs, sf = inverse[off : off + n], inverse[off + n : off + 2 * n]
        off += 2 * n
        group_blocks.append(np.stack([diag_block[g.first], fs, sf, diag_block[g.second]], axis=1))
        kept.append(((g.mask.T.astype(int) @ g.mask.astype(int)) > 0).ravel())
    # has[2 r + a, block]: entry (r, a) of the 2x2 block is in the pattern.
    has = np.zeros((4, unique.size), dtype=bool)
    has[0, diag_block] = has[3, diag_block] = True
    for blocks, keep in zip(group_blocks, kept, strict=True):
        for e in np.flatnonzero(keep):  # one (n,) index at a time, never an (n, 16) one
            has[_ENTRY_RA[e], blocks[:, _ENTRY_HALVES[e]]] = True
    counts = [has[a] + has[2 + a].astype(np.int64) for a in (0, 1)]  # rows per block column
    per_col = np.stack([np.bincount(block_col, c, minlength=n_vars) for c in counts], axis=1)
    indptr = np.concatenate([[0], np.cumsum(per_col.ravel())]).astype(np.int64)
    first_block = np.searchsorted(block_col, every)  # first block of each block column
    nnz = int(indptr[-1])
    # position[block, 2 r + a]: data position of entry (r, a) of the block (row r after
    # row 0 when that is stored too) in column 2 v + a.
    position = np.empty((unique.size, 4), dtype=np.int64)
    for a in (0, 1):
        before = np.cumsum(counts[a]) - counts[a]
        base = indptr[2 * block_col + a] + before - before[first_block[block_col]]
        position[:, a] = base
        position[:, 2 + a] = base + has[a]
    index = np.int32 if nnz < 2**31 and layout.n_cols < 2**31 else np.int64
    indices = np.empty(nnz, dtype=index)
    for ra in range(4):
        stored = has[ra]
        indices[position[stored, ra]] = 2 * block_row[stored] + ra // 2
    diagonal = position[diag_block][:, [0, 3]].ravel()
    n = layout.n_cols
    indptr = indptr.astype(index)
    pattern = NormalEquationsPattern(n, indptr, indices, diagonal, csc_template(indices, indptr, n))
    return pattern, BlockPlacement(position, group_blocks, kept, diag_block)


def block_columns(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """State columns of the 4 local columns of blocks on ``(first | second)``, shape (n, 4)."""
    first, second = 2 * first, 2 * second
    return np.stack([first, first + 1, second, second + 1], axis=1)


@dataclass(frozen=True, eq=False)
class ObservationScatter:
    """Where the observations' ``J_k^T J_k = [[M_k, -M_k], [-M_k, M_k]]`` go in the data of
    ``A^T A``: ``+M`` summed into the diagonal block of each pose and landmark, ``-M`` into
    the two blocks of each observed (pose, landmark) pair.

    The data of the observations' part of ``A^T A`` is one ``bincount`` of the block sums
    over `positions`; entries the observations' mask leaves out point to the spare position
    ``nnz``.
    """

    pose: np.ndarray
    """Pose of each observation, shape (n_obs,), int64."""
    landmark: np.ndarray
    """Landmark (0-based among the landmarks) of each observation, shape (n_obs,), int64."""
    pair: np.ndarray | None
    """Index of each observation's (pose, landmark) pair among the `n_pairs` observed
    ones, shape (n_obs,), int64; None when no pair is observed twice (then the pairs are
    the observations, in their order)."""
    n_pairs: int
    """Observed (pose, landmark) pairs."""
    positions: np.ndarray
    """Data positions, flat, shape (4 n_vars + 8 n_pairs,): entry ``(r, a)`` of the diagonal
    block of each variable (poses, then landmarks) as rows ``2 r + a`` of a (4, n_vars)
    array; then entry ``(r, a)`` of block (pose row, landmark column) of each pair as rows
    ``2 r + a`` of a (4, n_pairs) array, and the same of the transposed blocks."""

    def pair_sums(self, values: np.ndarray) -> np.ndarray:
        """``values`` (n_obs,) summed per pair, shape (n_pairs,)."""
        if self.pair is None:
            return values
        return np.bincount(self.pair, values, self.n_pairs)


def observation_scatter(
    placement: BlockPlacement,
    group: int,
    nnz: int,
    n_poses: int,
    pose: np.ndarray,
    landmark: np.ndarray,
) -> ObservationScatter:
    """`ObservationScatter` of the observation group ``group`` of a `block_placement`.

    Parameters
    ----------
    placement : BlockPlacement
    group : int
        The observations' group (``first`` the pose, ``second`` the landmark variable).
    nnz : int
        Stored entries of the pattern (the spare position).
    n_poses : int
        Variables ``0 .. n_poses - 1`` are poses, the others landmarks.
    pose, landmark : ndarray of int64, shape (n_obs,)
        Each observation's pose and landmark (0-based among the landmarks).
    """
    position, keep = placement.position, placement.kept[group].reshape(4, 4)
    blocks = placement.blocks[group]

    def positions_of(block_ids: np.ndarray, row: int, col: int) -> np.ndarray:
        # (4, m): entry (r, a) of each block, or the spare position where the mask of
        # J^T J's quadrant (rows row:row+2, columns col:col+2) leaves it out
        out = position[block_ids].T.copy()
        for ra in range(4):
            if not keep[row + ra // 2, col + ra % 2]:
                out[ra] = nnz
        return out

    diagonal_blocks = placement.diagonal_blocks
    pair_blocks, pair = _unique_inverse(blocks[:, 1], position.shape[0])
    transpose = np.empty(pair_blocks.size, dtype=np.int64)
    transpose[pair] = blocks[:, 2]  # every observation of a pair has the same sf block
    unique_pairs = pair_blocks.size == pair.size
    if unique_pairs:  # each pair observed once: the pairs in observation order
        pair_blocks, transpose = blocks[:, 1], blocks[:, 2]
    diagonal = np.concatenate(  # poses take quadrant ff of J^T J, landmarks ss
        [
            positions_of(diagonal_blocks[:n_poses], 0, 0),
            positions_of(diagonal_blocks[n_poses:], 2, 2),
        ],
        axis=1,
    )
    positions = np.concatenate(
        [
            diagonal.ravel(),
            positions_of(pair_blocks, 0, 2).ravel(),
            positions_of(transpose, 2, 0).ravel(),
        ]
    )
    return ObservationScatter(
        pose=pose,
        landmark=landmark,
        pair=None if unique_pairs else pair,
        n_pairs=int(pair_blocks.size),
        positions=positions,
    )


@dataclass(frozen=True, eq=False)
class SystemStructure:
    """Everything about a dataset's Gauss-Newton system that does not depend on ``x``.

    Built once per dataset (and prior weight) by `system_structure`: the whitening
    matrices, the pattern of ``A^T A``, where each observation's ``J^T J`` and ``J^T b`` go,
    and the constant contribution of the prior and the odometry (whose whitened Jacobians
    never change) to the data of ``A^T A``.
    """

    weights: Whitening
    """Whitening matrices of the dataset."""
    pattern: NormalEquationsPattern
    """Pattern of ``A^T A``."""
    observations: ObservationScatter
    """Where the observations' ``J^T J`` go."""
    odom_columns: np.ndarray
    """State columns of each odometry block's 4 columns, flat (n_odom * 4,)."""
    constant_positions: np.ndarray
    """Data positions the prior and the odometry fill, shape (n_constant,), int64."""
    constant_values: np.ndarray
    """Their (constant) part of ``A^T A`` there, shape (n_constant,)."""

    def normal_equations(self, blocks: WhitenedBlocks) -> tuple[scipy.sparse.csc_array, np.ndarray]:
        """``A^T A`` (CSC on `pattern`, a new data array) and ``A^T b`` (N,) of ``blocks``.

        Parameters
        ----------
        blocks : WhitenedBlocks
            A linearization of this structure's dataset, with Jacobians.

        Returns
        -------
        AtA : scipy.sparse.csc_array, shape (N, N)
        Atb : ndarray, shape (N,)
        """
        if blocks.obs_model_jacobians is None:
            raise ValueError("normal equations need the observation Jacobians")
        pattern, obs = self.pattern, self.observations
        n = pattern.n_cols
        n_poses = blocks.layout.n_poses
        n_landmarks = n // 2 - n_poses
        r = blocks.obs_residuals
        L = blocks.obs_landmark_jacobians
        if L is None:  # the linear model: L_k = W_l for every observation
            L = np.broadcast_to(blocks.obs_whitening[:, :, None], (2, 2, r.shape[0]))
        M, g = _landmark_half_products(L, r)
        diagonal = [
            np.concatenate(
                [np.bincount(obs.pose, m, n_poses), np.bincount(obs.landmark, m, n_landmarks)]
            )
            for m in M
        ]
        pair = [obs.pair_sums(m) for m in M]
        # + the 2x2 blocks [[s00, s01], [s01, s11]] on the diagonal, - on each pair's two
        values = np.concatenate(
            [*_block_entries(diagonal), *_block_entries(pair), *_block_entries(pair)]
        )
        values[4 * (n // 2) :] *= -1.0
        data = np.bincount(obs.positions, values, pattern.nnz + 1)
        data[self.constant_positions] += self.constant_values  # positions are distinct
        odom_Jtb = (blocks.odom_residuals @ blocks.odom_jacobian).ravel()
        Atb = np.bincount(self.odom_columns, odom_Jtb, minlength=n)
        Atb[:2] += blocks.prior_jacobian.T @ blocks.prior_residual
        for a in (0, 1):  # J_k^T b_k = [-L_k^T r_k ; L_k^T r_k]
            Atb[a : 2 * n_poses : 2] -= np.bincount(obs.pose, g[a], n_poses)
            Atb[2 * n_poses + a :: 2] += np.bincount(obs.landmark, g[a], n_landmarks)
        return pattern.matrix(data[: pattern.nnz]), Atb


def _landmark_half_products(
    L: np.ndarray, r: np.ndarray
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """``M_k = L_k^T L_k`` as its entries ``(M00, M01, M11)`` and ``L_k^T r_k`` as
    ``(g0, g1)``, each (n,), from the landmark halves ``L`` (2, 2, n) (``[r, a, k]``) and
    the whitened residuals ``r`` (n, 2)."""
    (l00, l01), (l10, l11) = L
    r0, r1 = r[:, 0], r[:, 1]
    m00 = l00 * l00
    m00 += l10 * l10
    m01 = l00 * l01
    m01 += l10 * l11
    m11 = l01 * l01
    m11 += l11 * l11
    g0 = l00 * r0
    g0 += l10 * r1
    g1 = l01 * r0
    g1 += l11 * r1
    return (m00, m01, m11), (g0, g1)


def _block_entries(sums: list[np.ndarray]) -> tuple[np.ndarray, ...]:
    """The entries ``2 r + a`` of the 2x2 blocks ``[[s00, s01], [s01, s11]]`` of ``sums`` =
    (s00, s01, s11), each (m,)."""
    s00, s01, s11 = sums
    return s00, s01, s01, s11


def system_structure(dataset: Dataset, prior: PriorWeight = "unit") -> SystemStructure:
    """`SystemStructure` of ``dataset``: computed once, reused by every linearization.

    The observation blocks' mask is that of the linear model's constant block, or all of
    the 2x4 block for bearing-range (whose Jacobians are dense but for coincidences).

    Parameters
    ----------
    dataset : Dataset
    prior : {'unit', 'odom'}
        Weight of the prior on pose 0.

    Returns
    -------
    SystemStructure
    """
    layout = dataset.layout
    weights = whitening(dataset, prior)
    t = np.arange(dataset.n_odometry, dtype=np.int64)
    obs_pose = np.asarray(dataset.pose_idx, dtype=np.int64)
    obs_landmark = layout.n_poses + np.asarray(dataset.landmark_idx, dtype=np.int64)
    odom_jacobian = weights.odometry @ odometry_jacobian()
    prior_jacobian = np.hstack([weights.prior, np.zeros((2, 2))])
    if dataset.model == "linear":
        obs_mask = (weights.landmark @ landmark_jacobian()) != 0.0
    else:
        obs_mask = np.ones((2, 4), dtype=bool)
    zero = np.zeros(1, dtype=np.int64)
    pattern, placement = block_placement(
        layout,
        [
            BlockGroup(zero, zero, prior_jacobian != 0.0),
            BlockGroup(t, t + 1, odom_jacobian != 0.0),
            BlockGroup(obs_pose, obs_landmark, obs_mask),
        ],
    )
    prior_entries, odom_entries = (placement.entries(g, pattern.nnz) for g in (0, 1))
    observations = observation_scatter(
        placement,
        2,
        pattern.nnz,
        layout.n_poses,
        obs_pose,
        np.asarray(dataset.landmark_idx, dtype=np.int64),
    )
    del placement
    constant = np.bincount(
        np.concatenate([prior_entries.ravel(), odom_entries.ravel()]),
        np.concatenate(
            [
                (prior_jacobian.T @ prior_jacobian).ravel(),
                np.tile((odom_jacobian.T @ odom_jacobian).ravel(), t.size),
            ]
        ),
        minlength=pattern.nnz + 1,
    )
    constant_positions = np.flatnonzero(constant[: pattern.nnz])
    return SystemStructure(
        weights=weights,
        pattern=pattern,
        observations=observations,
        odom_columns=block_columns(t, t + 1).ravel(),
        constant_positions=constant_positions,
        constant_values=constant[constant_positions],
    )
