"""Whitened sparse linearization of a whole pose graph, and its cost.

Row order: the gauge prior (3 rows, ``gauge='prior'`` only), then the relative-pose factors
(3 rows each), the landmark-xy factors and the bearing-range factors (2 rows each), each in
file order. Columns: `native.schema.pose_graph.PoseGraphLayout`; with ``gauge='fixed'`` pose 0's
three columns are left out (its step is zero). Each factor contributes::

    A_k = R_k [e_D_first | e_D_second],   b_k = -R_k e_k,    R_k^T R_k = Omega_k

so that ``A delta ~= b`` is the Gauss-Newton step and ``||b||^2`` the cost at the
linearization point. ``R_k`` is the upper Cholesky factor of the information (GTSAM's
``noiseModel::Gaussian::Information``); any square root gives the same ``A^T A``, ``A^T b``
and cost.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse

from ..schema.pose_graph import FactorTable, PoseGraph, PoseGraphError
from . import factors as factors


def sqrt_information(table: FactorTable) -> np.ndarray:
    """Upper-triangular ``R_k`` (k, d, d) with ``R_k^T R_k = Omega_k``."""
    try:
        L = np.linalg.cholesky(table.information)
    except np.linalg.LinAlgError as exc:
        raise PoseGraphError("an information matrix is not positive definite") from exc
    return np.swapaxes(L, -1, -2)


@dataclass(frozen=True, eq=False)
class WhitenedGraph:
    """A pose graph with its square-root informations computed once (for many linearizations)."""

    graph: PoseGraph
    """The problem."""
    convention: factors.Convention = "gtsam"
    """Residual convention of the relative-pose factors."""
    derivative: factors.Derivative = "exact"
    """Derivative of GTSAM's logmap (`native.pose_graph.factors.Derivative`)."""
    prior_pose: np.ndarray | None = None
    """Pose (3,) the gauge prior holds pose 0 at; None = pose 0's initial value, set by
    `whiten`."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "_sqrt", tuple(sqrt_information(t) for t in self.tables))
        object.__setattr__(self, "_cache", {})  # structure of A (linearize), entry-major R_k

    @property
    def tables(self) -> tuple[FactorTable, FactorTable, FactorTable]:
        """``(relative_pose, landmark_xy, bearing_range)``."""
        g = self.graph
        return (g.relative_pose, g.landmark_xy, g.bearing_range)

    @property
    def sqrt_informations(self) -> tuple[np.ndarray, ...]:
        """``R_k`` per table, in the order of `tables`."""
        return self._sqrt  # type: ignore[attr-defined]

    @property
    def n_cols(self) -> int:
        """Columns of ``A``: the layout's, less pose 0's three with a fixed gauge."""
        n = self.graph.layout.n_cols
        return n - 3 if self.graph.gauge == "fixed" and self.graph.n_poses else n


def whiten(
    graph: PoseGraph,
    poses0: np.ndarray,
    convention: factors.Convention = "gtsam",
    derivative: factors.Derivative = "exact",
) -> WhitenedGraph:
    """`WhitenedGraph` of ``graph`` whose gauge prior holds pose 0 at ``poses0[0]``."""
    prior = np.asarray(poses0, dtype=float)[0].copy() if graph.n_poses else None
    return WhitenedGraph(graph, convention, derivative, prior)


def residuals(
    wg: WhitenedGraph, poses: np.ndarray, landmarks: np.ndarray, *, jacobians: bool = True
) -> list[tuple[Any, ...]]:
    """Per block (prior, then the three tables): ``(e, J_first, J_second, R, first,
    second)`` with ``e (k, d)``, Jacobians (k, d, 3) and (k, d, 3 or 2), ``R`` (k or 1, d,
    d) and the variable indices (k,); the Jacobians are None unless ``jacobians``."""
    g = wg.graph
    out: list[tuple[Any, ...]] = []
    if g.gauge == "prior" and g.n_poses:
        assert wg.prior_pose is not None
        e, J = factors.pose_prior(poses[0], wg.prior_pose)
        R = np.eye(3)[None] / g.prior_sigma
        zero = np.zeros(1, dtype=np.int64)
        out.append((e[None], J[None], np.zeros((1, 3, 0)), R, zero, zero))
    rp, xy, br = wg.tables
    R_rp, R_xy, R_br = wg.sqrt_informations
    cache = wg._cache  # type: ignore[attr-defined]
    if "z_trig" not in cache:  # the measured headings' cosines: the same at every point
        cache["z_trig"] = (np.cos(rp.z[:, 2]), np.sin(rp.z[:, 2]))
    e, Ji, Jj = factors.relative_pose_of(
        poses, rp.i, rp.j, rp.z, cache["z_trig"], wg.convention, wg.derivative, jacobians=jacobians
    )
    out.append((e, Ji, Jj, R_rp, rp.i, rp.j))
    for table, R, fn in ((xy, R_xy, factors.landmark_xy), (br, R_br, factors.bearing_range)):
        if table.size:
            e, Jp, Jl = fn(poses[table.i], landmarks[table.j], table.z, jacobians=jacobians)
        else:  # no such factor: empty blocks without the factor's numpy calls
            e, Jp, Jl = np.zeros((0, 2)), np.zeros((0, 2, 3)), np.zeros((0, 2, 2))
        out.append((e, Jp, Jl, R, table.i, table.j))
    return out


def cost(wg: WhitenedGraph, poses: np.ndarray, landmarks: np.ndarray) -> float:
    """``sum_k ||R_k e_k||^2`` at ``(poses, landmarks)`` (twice GTSAM's error)."""
    total = 0.0
    for e, *_, R, _, _ in residuals(wg, poses, landmarks, jacobians=False):
        w = np.einsum("kij,kj->ki", R, e)
        total += float(np.einsum("ki,ki->", w, w))
    return total


RELATIVE_POSE_ZEROS = ((2, 0), (2, 1), (2, 3), (2, 4))
"""Entries of a whitened 3x6 relative-pose block that are zero by construction: the theta
rows of ``e_D_pose_i = -J Ad`` and ``e_D_pose_j = J`` are ``(0, 0, -1)`` and ``(0, 0, 1)``
for every convention and derivative, and the upper-triangular ``R`` keeps them so. Left
out of ``A`` (they would only add structural fill to ``A^T A``)."""


@dataclass(frozen=True, eq=False)
class _Pattern:
    """CSR structure of ``A`` and where each computed value goes in it."""

    indptr: np.ndarray
    indices: np.ndarray
    order: np.ndarray
    """``data = values[order]``."""
    keep: tuple[np.ndarray, ...]
    """Per block kind, the flat (d * width) entries that are stored."""


def _pattern(wg: WhitenedGraph, blocks: list[tuple[Any, ...]]) -> _Pattern:
    """Row/column structure of `linearize`'s ``A``; the same at every linearization point."""
    g = wg.graph
    layout = g.layout
    rows, cols, keeps = [], [], []
    row0 = 0
    for n, (e, _, J2, _, first, second) in enumerate(blocks):
        k, d = e.shape
        w2 = J2.shape[-1]
        pose_second = n < len(blocks) - 2
        keep = np.ones((d, 3 + w2), dtype=bool)
        if pose_second and w2 == 3:
            for entry in RELATIVE_POSE_ZEROS:
                keep[entry] = False
        keep = keep.ravel()
        keeps.append(keep)
        c2 = layout.pose_columns(second) if pose_second else layout.landmark_columns(second)
        block_cols = np.concatenate(
            [layout.pose_columns(first)[:, None] + np.arange(3), c2[:, None] + np.arange(w2)],
            axis=1,
        )
        block_rows = row0 + d * np.arange(k)[:, None] + np.arange(d)
        shape = (k, d, 3 + w2)
        flat = (k, d * (3 + w2))
        rows.append(np.broadcast_to(block_rows[:, :, None], shape).reshape(flat)[:, keep].ravel())
        cols.append(np.broadcast_to(block_cols[:, None, :], shape).reshape(flat)[:, keep].ravel())
        row0 += k * d
    assert row0 == g.n_rows, (row0, g.n_rows)
    row = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
    col = np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64)
    if wg.n_cols != layout.n_cols:  # fixed gauge: pose 0's columns are not unknowns
        col = col - 3
    stored = np.flatnonzero(col >= 0)
    order = stored[np.lexsort((col[stored], row[stored]))]
    indptr = np.zeros(g.n_rows + 1, dtype=np.int64)
    np.cumsum(np.bincount(row[order], minlength=g.n_rows), out=indptr[1:])
    return _Pattern(indptr, col[order].astype(np.int32), order, tuple(keeps))


def linearize(
    wg: WhitenedGraph, poses: np.ndarray, landmarks: np.ndarray
) -> tuple[scipy.sparse.csr_array, np.ndarray]:
    """Whitened system ``A (n_rows, n_cols)``, ``b (n_rows,)`` at ``(poses, landmarks)``.

    The CSR structure is computed at the first call and kept in ``wg`` (it does not depend
    on the linearization point); later calls only fill in the values.

    Parameters
    ----------
    wg : WhitenedGraph
    poses : ndarray, shape (n_poses, 3)
    landmarks : ndarray, shape (n_landmarks, 2)

    Returns
    -------
    A : scipy.sparse.csr_array, shape (graph.n_rows, wg.n_cols)
    b : ndarray, shape (graph.n_rows,)
    """
    g = wg.graph
    assert poses.shape == (g.n_poses, 3), poses.shape
    assert landmarks.shape == (g.n_landmarks, 2), landmarks.shape
    blocks = residuals(wg, poses, landmarks)
    cache = wg._cache  # type: ignore[attr-defined]
    if "pattern" not in cache:
        cache["pattern"] = _pattern(wg, blocks)
    pattern: _Pattern = cache["pattern"]
    vals, rhs = [], []
    for (e, J1, J2, R, _, _), keep in zip(blocks, pattern.keep, strict=True):
        k, d = e.shape
        R = np.broadcast_to(R, (k, d, d))
        block = R @ np.concatenate([J1, J2], axis=-1)  # (k, d, 3 + w2)
        vals.append(block.reshape(k, keep.size)[:, keep].ravel())
        rhs.append(-np.einsum("kij,kj->ki", R, e).ravel())
    val = np.concatenate(vals) if vals else np.zeros(0)
    A = scipy.sparse.csr_array(
        (val[pattern.order], pattern.indices, pattern.indptr), shape=(g.n_rows, wg.n_cols)
    )
    b = np.concatenate(rhs) if rhs else np.zeros(0)
    assert b.shape == (g.n_rows,)
    return A, b


@dataclass(frozen=True, eq=False)
class BlockKind:
    """The variables of one block kind of `residuals` (the prior or one factor table)."""

    first: np.ndarray
    """Pose index of local columns 0:3, shape (k,)."""
    second: np.ndarray
    """Pose or landmark index of local columns 3:width, shape (k,)."""
    second_is_pose: bool
    """Whether ``second`` indexes poses (relative pose) or landmarks."""
    width: int
    """Local columns: 6 (pose-pose), 5 (pose-landmark) or 3 (the gauge prior)."""


@dataclass(frozen=True, eq=False)
class WhitenedBlock:
    """Whitened Jacobians and right-hand sides of one block kind at one point, entry-major
    (each entry's ``k`` values contiguous, for the per-entry products of the normal
    equations)."""

    At: np.ndarray
    """``A_k = R_k [e_D_first | e_D_second]`` as ``At[r, c, k]``, shape (d, width, k)."""
    bt: np.ndarray
    """``b_k = -R_k e_k`` as ``bt[r, k]``, shape (d, k)."""
    zeros: tuple[tuple[int, int], ...] = ()
    """Entries ``(r, c)`` of every ``A_k`` that are zero by construction
    (`RELATIVE_POSE_ZEROS` for the relative-pose block)."""


def block_kinds(wg: WhitenedGraph) -> list[BlockKind]:
    """`BlockKind` of each block of `residuals`, in its order."""
    g = wg.graph
    out = []
    if g.gauge == "prior" and g.n_poses:
        zero = np.zeros(1, dtype=np.int64)
        out.append(BlockKind(zero, zero, True, 3))
    rp, xy, br = wg.tables
    out.append(BlockKind(rp.i, rp.j, True, 6))
    out += [BlockKind(t.i, t.j, False, 5) for t in (xy, br)]
    return out


def whitened_blocks(
    wg: WhitenedGraph, poses: np.ndarray, landmarks: np.ndarray
) -> list[WhitenedBlock]:
    """`WhitenedBlock` of each block kind at ``(poses (n_poses, 3), landmarks (n_landmarks,
    2))``, in the order of `block_kinds`: what ``A`` and ``b`` of `linearize` hold, per
    factor."""
    g = wg.graph
    assert poses.shape == (g.n_poses, 3), poses.shape
    assert landmarks.shape == (g.n_landmarks, 2), landmarks.shape
    kinds = block_kinds(wg)
    cache = wg._cache  # type: ignore[attr-defined]
    out = []
    for n, (e, J1, J2, R, _, _) in enumerate(residuals(wg, poses, landmarks)):
        k, d = e.shape
        if k == 0:
            width = kinds[n].width
            out.append(WhitenedBlock(At=np.zeros((d, width, 0)), bt=np.zeros((d, 0))))
            continue
        if ("Rt", n) not in cache:  # R_k entry-major, computed once per graph
            cache[("Rt", n)] = np.ascontiguousarray(
                np.broadcast_to(R, (k, d, d)).transpose(1, 2, 0)
            )
        Rt = cache[("Rt", n)]
        Jt = np.concatenate([J1.transpose(1, 2, 0), J2.transpose(1, 2, 0)], axis=1)
        et = np.ascontiguousarray(e.T)
        At = np.empty(Jt.shape)
        bt = np.empty((d, k))
        for r in range(d):  # row r of R_k J_k and of -R_k e_k (R_k upper triangular)
            np.multiply(Rt[r, r], Jt[r], out=At[r])
            np.multiply(Rt[r, r], et[r], out=bt[r])
            for c in range(r + 1, d):
                At[r] += Rt[r, c] * Jt[c]
                bt[r] += Rt[r, c] * et[c]
        np.negative(bt, out=bt)
        relative = kinds[n].second_is_pose and kinds[n].width == 6
        out.append(WhitenedBlock(At=At, bt=bt, zeros=RELATIVE_POSE_ZEROS if relative else ()))
    return out
