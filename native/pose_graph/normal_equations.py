"""The normal equations of a planar pose graph on a sparsity structure computed once.

The pattern of ``A^T A`` depends on which variables each factor links, never on the
linearization point, so it is computed once per graph (`normal_equations_structure`),
with the position in its data array of every entry of every factor's ``A_k^T A_k``.
Each Gauss-Newton or LM iteration then forms the whitened blocks ``A_k``, ``b_k``
(`native.pose_graph.linearization.whitened_blocks`) and scatters::

    A^T A = sum_k A_k^T A_k        A_k (d, w): factor k's whitened Jacobian on its
    A^T b = sum_k A_k^T b_k        w = 3 + 3 (pose-pose), 3 + 2 (pose-landmark), 3 (prior)

into the fixed data array with one ``numpy.bincount`` (no sparse matrix product, no
index sorting, no scipy format checks per iteration). Only the **lower triangle** is
stored: CHOLMOD reads no other (`NormalEquationsSolver`), and each factor contributes the
``w (w + 1) / 2`` entries of the upper triangle of its symmetric ``A_k^T A_k``, each of
which lands on exactly one lower-triangular entry. `NormalEquationsStructure.full`
mirrors it for the solvers that need both triangles (SuperLU).

With ``gauge='fixed'`` pose 0's columns are not unknowns: its entries go to a discarded
slot. The pattern always holds every diagonal entry, where LM adds its ``lambda I``.

Reference: Dellaert & Kaess, *Factor Graphs for Robot Perception* (2017), section 2.4
(the information form ``A^T A``); GTSAM ``HessianFactor``.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.sparse

from ..solvers.fixed_pattern import csc_template, on_template
from ..solvers.registry import SolverName, SymbolicCache, solve_normal_equations, solver_spec
from .linearization import WhitenedGraph, block_kinds, whitened_blocks


@functools.cache
def _upper(width: int) -> tuple[np.ndarray, np.ndarray]:
    """Local ``(i, j)``, ``i <= j``, of a symmetric ``width x width`` block, row-major."""
    i, j = np.triu_indices(width)
    return i.astype(np.int64), j.astype(np.int64)


@functools.cache
def _row_plan(
    d: int, w: int, zeros: tuple[tuple[int, int], ...]
) -> tuple[tuple[tuple[int, int, tuple[int, ...]], ...], tuple[tuple[int, ...], ...]]:
    """For a block kind of ``d`` rows and ``w`` columns whose entries ``zeros`` are
    structurally 0: per upper entry ``(a, c)`` of ``A_k^T A_k`` (row-major), the rows
    where both columns are non-zero; per column ``a``, its non-zero rows (for ``A_k^T b_k``).
    The same for every linearization, so computed once per kind."""
    zero = set(zeros)
    i, j = _upper(w)
    products = tuple(
        (a, c, tuple(r for r in range(d) if (r, a) not in zero and (r, c) not in zero))
        for a, c in zip(i.tolist(), j.tolist(), strict=True)
    )
    gradients = tuple(tuple(r for r in range(d) if (r, a) not in zero) for a in range(w))
    return products, gradients


@dataclass(frozen=True, eq=False)
class NormalEquationsStructure:
    """Lower-triangular CSC pattern of ``A^T A`` of one whitened graph and where each
    factor's entries go."""

    n_cols: int
    """``N``, the unknowns (`WhitenedGraph.n_cols`)."""
    indptr: np.ndarray
    """CSC column pointers, shape (N + 1,)."""
    indices: np.ndarray
    """CSC row indices (``>=`` their column), sorted within each column, shape (nnz,)."""
    diagonal: np.ndarray
    """Position in the data array of each diagonal entry ``(c, c)``, shape (N,)."""
    entries: np.ndarray
    """Data position of every upper-triangular local entry of every factor's ``A_k^T
    A_k``, blocks in the order of `whitened_blocks`, factor-major: shape (sum_k w(w+1)/2,);
    ``nnz`` for the entries of a fixed pose 0 (discarded)."""
    doubled: np.ndarray
    """Positions in `entries` of the cross entries of a factor whose two variables are
    one (a self-loop): their mirror lands on the same entry, so they count twice."""
    columns: np.ndarray
    """Unknown of every local column of every factor, factor-major, shape (sum_k w,);
    ``N`` for a fixed pose 0 (discarded)."""
    template: scipy.sparse.csc_array
    """The lower-triangular pattern (`native.solvers.fixed_pattern.csc_template`); `lower`
    copies it."""

    @property
    def nnz(self) -> int:
        """Stored entries (lower triangle and diagonal)."""
        return int(self.indices.size)

    def lower(self, data: np.ndarray) -> scipy.sparse.csc_array:
        """The lower triangle of ``A^T A`` holding ``data (nnz,)``; index arrays shared with
        `template` (never written to), so scipy's checks are not repeated."""
        assert data.shape == (self.nnz,), data.shape
        return on_template(self.template, data)

    def full(self, data: np.ndarray) -> scipy.sparse.csc_array:
        """``A^T A`` with both triangles (for SuperLU), from the lower-triangular ``data``."""
        lower = self.lower(data)
        strict = scipy.sparse.csc_array(scipy.sparse.tril(lower, k=-1, format="csc"))
        return scipy.sparse.csc_array(lower + strict.T)


def _variables(wg: WhitenedGraph) -> tuple[np.ndarray, np.ndarray]:
    """First unknown (``-3`` for a fixed pose 0) and width of each variable: poses
    ``0 .. n_poses - 1`` (3 columns), then landmarks (2 columns)."""
    g = wg.graph
    shift = g.layout.n_cols - wg.n_cols  # 3 with a fixed gauge: pose 0's columns left out
    n_p, n_l = g.n_poses, g.n_landmarks
    first = np.concatenate([3 * np.arange(n_p), 3 * n_p + 2 * np.arange(n_l)]) - shift
    width = np.concatenate([np.full(n_p, 3), np.full(n_l, 2)]).astype(np.int64)
    return first.astype(np.int64), width


def _local_sides(width: int) -> tuple[np.ndarray, np.ndarray]:
    """Side (0 first variable, 1 second) and component of each local column."""
    local = np.arange(width)
    return (local >= 3).astype(np.int64), np.where(local >= 3, local - 3, local)


def normal_equations_structure(wg: WhitenedGraph) -> NormalEquationsStructure:
    """`NormalEquationsStructure` of ``wg``: computed once, valid at every linearization point.

    The pattern is built block by block (one variable pair each), then expanded to
    entries: the lower triangle of each variable's diagonal block first in its columns,
    then one full block per linked variable below it, in variable order.

    Parameters
    ----------
    wg : WhitenedGraph

    Returns
    -------
    NormalEquationsStructure
    """
    n = wg.n_cols
    col0, width = _variables(wg)
    n_p = wg.graph.n_poses
    kinds = block_kinds(wg)
    pairs = [(k.first, k.second if k.second_is_pose else k.second + n_p) for k in kinds]
    pattern = _lower_pattern(n, col0, width, pairs)
    entries_, doubled_, columns_ = [], [], []
    start = 0
    for (f, t), kind in zip(pairs, kinds, strict=True):
        pos, doubled, columns = _kind_entries(kind.width, f, t, col0, width, pattern)
        columns_.append(columns)
        entries_.append(pos.ravel())
        doubled_.append(start + np.flatnonzero(doubled.ravel()))
        start += pos.size
    index = np.int32 if pattern.nnz < 2**31 else np.int64
    template = csc_template(pattern.indices.astype(index), pattern.indptr.astype(index), n)
    empty = np.zeros(0, dtype=np.int64)
    return NormalEquationsStructure(
        n_cols=n,
        indptr=template.indptr,
        indices=template.indices,
        diagonal=pattern.indptr[:-1].copy(),  # the diagonal entry heads every column
        entries=np.concatenate(entries_) if entries_ else empty,
        doubled=np.concatenate(doubled_) if doubled_ else empty,
        columns=np.concatenate(columns_) if columns_ else empty,
        template=template,
    )


class _Pattern(NamedTuple):
    """The lower-triangular pattern and its off-diagonal variable blocks."""

    indptr: np.ndarray
    """CSC column pointers (int64), shape (N + 1,)."""
    indices: np.ndarray
    """CSC row indices (int64), shape (nnz,)."""
    nnz: int
    """Stored entries."""
    blocks: np.ndarray
    """Sorted keys ``v * n_var + u`` of the off-diagonal blocks (row variable u > v)."""
    offset: np.ndarray
    """Rows above each block in its column, the diagonal block excluded."""
    n_var: int
    """Variables (poses, then landmarks)."""


def _lower_pattern(
    n: int, col0: np.ndarray, width: np.ndarray, pairs: list[tuple[np.ndarray, np.ndarray]]
) -> _Pattern:
    """The pattern built block by block (one variable pair each), then expanded to entries:
    each variable's diagonal block first in its columns, then its linked blocks below."""
    n_var = col0.size
    # Off-diagonal lower blocks (row variable u > column variable v), sorted by column.
    us = np.concatenate([np.maximum(f, t) for f, t in pairs]) if pairs else np.zeros(0, np.int64)
    vs = np.concatenate([np.minimum(f, t) for f, t in pairs]) if pairs else np.zeros(0, np.int64)
    linked = (us != vs) & (col0[vs] >= 0)
    blocks = np.unique(vs[linked] * n_var + us[linked])
    bu, bv = blocks % n_var, blocks // n_var
    height = width[bu]
    before = np.cumsum(height) - height  # rows of the blocks before, over all columns
    col_start = np.searchsorted(bv, bv)  # first block of the same column
    offset = before - before[col_start]  # rows above the block, diagonal block excluded
    below = np.bincount(bv, height, minlength=n_var).astype(np.int64)
    present = np.flatnonzero(col0 >= 0)
    counts = np.zeros(n, dtype=np.int64)
    for a in range(3):
        has = present[width[present] > a]
        counts[col0[has] + a] = width[has] - a + below[has]
    nnz = int(counts.sum())
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=indptr[1:])
    indices = np.empty(nnz, dtype=np.int64)
    for a in range(3):
        for r in range(a, 3):
            has = present[width[present] > r]
            indices[indptr[col0[has] + a] + r - a] = col0[has] + r
        for r in range(3):
            has = np.flatnonzero((width[bv] > a) & (height > r))
            v = bv[has]
            indices[indptr[col0[v] + a] + width[v] - a + offset[has] + r] = col0[bu[has]] + r
    return _Pattern(indptr, indices, nnz, blocks, offset, n_var)


def _kind_entries(
    w: int,
    f: np.ndarray,
    t: np.ndarray,
    col0: np.ndarray,
    width: np.ndarray,
    pattern: _Pattern,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For one block kind of width ``w`` linking variables ``f``, ``t`` (k,): the data position
    of each upper local entry (``(w(w+1)/2, k)``, ``nnz`` if discarded), which of them count
    twice (self-loops), and the unknown of each local column (``(w * k,)``, ``N`` if fixed)."""
    indptr, nnz, blocks = pattern.indptr, pattern.nnz, pattern.blocks
    n = indptr.size - 1
    side, comp = _local_sides(w)
    var = np.stack([f, t])[side]  # (w, k): variable of each local column
    cols = col0[var] + comp[:, None]
    columns = np.where(cols >= 0, cols, n).ravel()
    head = indptr[np.maximum(cols, 0)]  # first stored entry of each local column
    # a factor links one pair of variables: one off-diagonal block, looked up once
    key = np.minimum(f, t) * pattern.n_var + np.maximum(f, t)
    b = np.minimum(np.searchsorted(blocks, key), max(blocks.size - 1, 0))
    off = pattern.offset[b] if blocks.size else np.zeros_like(key)
    f_row = col0[f] > col0[t]  # the first variable's rows lie below the second's
    width_t = width[t]
    i, j = _upper(w)
    pos = np.empty((i.size, f.size), dtype=np.int64)
    doubled = np.zeros(pos.shape, dtype=bool)
    loops = np.flatnonzero(f == t) if side[-1] else np.zeros(0, dtype=np.int64)
    for m in range(i.size):
        p, q = i[m], j[m]  # local columns, p <= q
        if side[p] == side[q]:  # one variable's diagonal block: row comp[q], column comp[p]
            pos[m] = head[p] + (comp[q] - comp[p])
            gone = cols[p] < 0
        else:  # the off-diagonal block, below the column variable's diagonal block
            below_t = head[q] + (width_t - comp[q] + comp[p]) + off
            below_f = head[p] + (3 - comp[p] + comp[q]) + off
            pos[m] = np.where(f_row, below_t, below_f)
            gone = (cols[p] < 0) | (cols[q] < 0)
            if loops.size:  # a self-loop's cross entries land in its diagonal block
                lo = np.minimum(cols[p, loops], cols[q, loops])
                hi = np.maximum(cols[p, loops], cols[q, loops])
                pos[m, loops] = indptr[np.maximum(lo, 0)] + hi - lo
                doubled[m, loops] = lo == hi
        pos[m, gone] = nnz
        doubled[m, gone] = False
    return pos, doubled, columns


@dataclass(frozen=True, eq=False)
class NormalEquations:
    """``A^T A`` (lower triangle, on a `NormalEquationsStructure`), ``A^T b`` and the cost
    ``||b||^2`` at one linearization point."""

    data: np.ndarray
    """Lower-triangular data of ``A^T A``, shape (nnz,)."""
    Atb: np.ndarray
    """``A^T b``, shape (N,)."""
    cost: float
    """``||b||^2``, the chi2 at the linearization point."""


def normal_equations(
    wg: WhitenedGraph,
    structure: NormalEquationsStructure,
    poses: np.ndarray,
    landmarks: np.ndarray,
) -> NormalEquations:
    """`NormalEquations` at ``(poses (n_poses, 3), landmarks (n_landmarks, 2))``.

    Raises
    ------
    native.course.bearing_range.ZeroRangeError
        A bearing is undefined at this point.
    """
    blocks = whitened_blocks(wg, poses, landmarks)
    products, gradients, total = [], [], 0.0
    for block in blocks:
        At, bt = block.At, block.bt  # (d, w, k), (d, k)
        d, w, k = At.shape
        if k == 0:  # a kind without factors has no entries in `structure.entries`
            continue
        product_rows, gradient_rows = _row_plan(d, w, block.zeros)
        product = np.empty((len(product_rows), k))
        for m, (a, c, rows) in enumerate(product_rows):  # entry (a, c) of every A_k^T A_k
            np.multiply(At[rows[0], a], At[rows[0], c], out=product[m])
            for r in rows[1:]:
                product[m] += At[r, a] * At[r, c]
        gradient = np.empty((w, k))
        for a, rows in enumerate(gradient_rows):
            np.multiply(At[rows[0], a], bt[rows[0]], out=gradient[a])
            for r in rows[1:]:
                gradient[a] += At[r, a] * bt[r]
        products.append(product.ravel())
        gradients.append(gradient.ravel())
        total += float(np.einsum("rk,rk->", bt, bt))
    contributions = np.concatenate(products) if products else np.zeros(0)
    nnz, n = structure.nnz, structure.n_cols
    data = np.bincount(structure.entries, contributions, minlength=nnz + 1)
    if structure.doubled.size:
        doubled = structure.doubled
        data += np.bincount(structure.entries[doubled], contributions[doubled], minlength=nnz + 1)
    weights = np.concatenate(gradients) if gradients else np.zeros(0)
    Atb = np.bincount(structure.columns, weights, minlength=n + 1)
    return NormalEquations(data=data[:nnz], Atb=Atb[:n], cost=total)


def _damped(structure: NormalEquationsStructure, data: np.ndarray, damping: float) -> np.ndarray:
    """``data`` of ``A^T A + damping I`` (a copy when ``damping`` > 0)."""
    if damping == 0.0:
        return data
    out = data.copy()
    out[structure.diagonal] += damping
    return out


class NormalEquationsSolver:
    """One method of `native.solvers.registry` that factorizes ``A^T A`` (``factorizes == 'AtA'``),
    applied to `NormalEquations` by `native.solvers.registry.solve_normal_equations`: ``cholmod``
    gets the lower triangle and refactorizes one factor in place
    (``SymbolicCache(defer_factor=True)``: analysed once, AMD or METIS from
    `native.solvers.cholmod.CHOLMOD_METIS_MIN_COLS` unknowns, the factor never exported), the
    others both triangles.

    Simplicial, as `native.solvers.registry.solve_cholmod`: measured side by side with the OpenBLAS
    serial the system links, supernodal is no faster on w10000 (30,000 unknowns, the most
    fill of the public files) and slower on intel and victoria_park, so one mode serves
    every size (docs/performance.md, "Pose graphs").
    """

    def __init__(self, structure: NormalEquationsStructure, method: SolverName | str) -> None:
        if solver_spec(method).factorizes != "AtA":
            raise ValueError(f"{method} factorizes A itself, not AᵀA")
        self.structure = structure
        self.method = method
        self._cache = SymbolicCache(defer_factor=True)  # the other methods ignore it
        self.seconds = 0.0
        """Time spent in the solves so far."""

    def solve(self, system: NormalEquations, damping: float = 0.0) -> np.ndarray:
        """``x (N,)`` of ``(A^T A + damping I) x = A^T b``; raises
        `numpy.linalg.LinAlgError` where CHOLMOD finds the matrix not positive definite in
        double precision."""
        t0 = time.perf_counter()
        data = _damped(self.structure, system.data, damping)
        lower_only = self.method == "cholmod"  # CHOLMOD reads no other triangle
        matrix = self.structure.lower(data) if lower_only else self.structure.full(data)
        x = solve_normal_equations(matrix, system.Atb, self.method, reuse=self._cache).x
        self.seconds += time.perf_counter() - t0
        assert x.shape == (self.structure.n_cols,), x.shape
        return x
