"""One per-factor linearization check for every problem: two sides' whitened blocks of each
factor (`compare.problem.FactorBlock` rows, the factor's own columns) compared by their
contribution to the normal equations, against a bound derived from floating-point error.

The sides may whiten with different square roots of the same information (native the
symmetric one or a Cholesky factor, GTSAM its Cholesky factor), so each factor ``k`` with
whitened Jacobian ``A_k`` (d × w over its own w columns) and right-hand side ``b_k`` (d,) is
compared by the blocks that do not depend on the root::

    H_k = A_kᵀ A_k   (w × w)      g_k = A_kᵀ b_k   (w,)

Rounding. Each side computes every entry of ``A_k`` through at most `JACOBIAN_ROUNDINGS`
rounded operations; a column of ``A_k`` is a rotated and whitened vector, so an entry's
error is bounded relative to the column's length (a rotation's components round relative
to the vector, not to themselves), and ``b_k``'s by `compare.checks.optimality`'s residual
bound restricted to the factor::

    |δA_k[:, c]| <= dA_c = gamma_J ||A_k[:, c]||              gamma_J = gamma_64
    |δb_k|       <= rho  = gamma_R (||b_k|| + || |A_k| |x_k| || + m_k)   gamma_R = GAMMA
    (m_k: the measurement's own magnitude whitened, ``||W_k||₂ max|z_k|``: a bearing
    stored as z + 2π·10⁵ is known to ~1e-10 rad only)

and forming the products adds ``gamma_d`` (a dot product of d terms, Higham 2002, §3.1).
Per side, entrywise::

    |δH| <= |dA|ᵀ|A| + |A|ᵀ|dA| + |dA|ᵀ|dA| + gamma_d (|A| + |dA|)ᵀ(|A| + |dA|)
    |δg| <= |dA|ᵀ(|b| + rho) + |A|ᵀ rho + gamma_d (|A| + |dA|)ᵀ(|b| + rho)

Both sides compute the same exact ``H_k, g_k``, so ``|H_a - H_b| <= δH_a + δH_b``: the
check's figures are ``max |H_a - H_b| / (δH_a + δH_b)`` and the same for ``g``, and a factor
agrees when both are <= 1. GTSAM's ``sparseJacobian_`` leaves out entries with
``|value| <= 1e-12`` (`slam_gtsam.linearization.SPARSE_JACOBIAN_DROP`): an entry GTSAM shows
as 0 may be that large, which its side's bound carries. A side's entries in the factor's
rows outside its columns (``structure``) cannot come from rounding (an entry is computed
only for a variable the factor depends on): any fails.

A factor beyond the bound either is *named* — the side's blocks with the reference's own
formula (`compare.checks.pose_graph_linearization`: GTSAM's approximate
``Pose2::LogmapDerivative``) match the reference within the same bound, that formula's own
cancellation included — or it fails. No figure here was measured.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam_gtsam.linearization import SPARSE_JACOBIAN_DROP

from ..problem import FactorBlock
from .criteria import Criterion
from .optimality import GAMMA, UNIT_ROUNDOFF

JACOBIAN_ROUNDINGS = 64
"""``k`` of ``gamma_J``: an upper count of the rounded operations behind one Jacobian entry.
The longest chain is ``∂e/∂θ_i`` of a relative pose in GTSAM's convention, exact
derivative: the error pose (rotate a difference and compose with ``z⁻¹``: 12, sin/cos each
within 1 ulp), ``Logmap``'s ratios (``θ/2 cot(θ/2)``, ``1/(a² + b²)``: 9), the
``J_r⁻¹`` entry (2 products, 1 sum: 3), its product with the adjoint (3 products, 2 sums:
5), whitening by ``R`` (3 products, 2 sums: 5) — 34 (the course's bearing-range Jacobian:
12); rounded up to the next power of two for libm and GTSAM's own order of operations."""

GAMMA_J = JACOBIAN_ROUNDINGS * UNIT_ROUNDOFF / (1.0 - JACOBIAN_ROUNDINGS * UNIT_ROUNDOFF)
"""``gamma_J`` for ``k = JACOBIAN_ROUNDINGS``."""


def gamma(k: int) -> float:
    """``gamma_k = k u / (1 - k u)``."""
    return k * UNIT_ROUNDOFF / (1.0 - k * UNIT_ROUNDOFF)


@dataclass(frozen=True, eq=False)
class SideBlocks:
    """One side's linearization of the factors of one kind, with its rounding bounds."""

    A: np.ndarray
    """Whitened Jacobian blocks over each factor's own columns, (k, d, w)."""
    b: np.ndarray
    """Whitened right-hand sides, (k, d)."""
    stray: np.ndarray
    """Sum of squares of each factor's entries outside its columns, (k,)."""
    A_rounding: np.ndarray
    """Bound on the rounding of each entry of `A`, (k, d, w) (module docstring)."""
    b_rounding: np.ndarray
    """Bound ``rho`` on the rounding of each entry of `b`, (k, d)."""

    @property
    def size(self) -> int:
        """Factors."""
        return int(self.A.shape[0])


def gather(
    rows: np.ndarray,
    cols: np.ndarray,
    vals: np.ndarray,
    b: np.ndarray,
    block: FactorBlock,
    columns: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A_k (k, d, w), b_k (k, d), stray (k,))`` of ``block``'s factors from triplets of a
    whitened system: factor ``f`` owns rows ``block.first_row + f d ..`` and the columns
    ``columns[f] (w,)`` (-1: unused), stray the squares of its entries elsewhere."""
    k, d, w = block.count, block.rows, columns.shape[1]
    A = np.zeros((k, d, w))
    stray = np.zeros(k)
    inside = (rows >= block.first_row) & (rows < block.first_row + k * d)
    r, c, v = rows[inside] - block.first_row, cols[inside], vals[inside]
    f, local = r // d, r % d
    match = (columns[f] == c[:, None]) & (columns[f] >= 0)  # (nnz, w)
    found = match.any(axis=1)
    slot = np.argmax(match, axis=1)
    np.add.at(A, (f[found], local[found], slot[found]), v[found])
    np.add.at(stray, f[~found], v[~found] ** 2)
    rhs = np.asarray(b[block.first_row : block.first_row + k * d], dtype=float).reshape(k, d)
    return A, rhs, stray


def side_blocks(
    A: np.ndarray,
    b: np.ndarray,
    stray: np.ndarray,
    values: np.ndarray,
    *,
    measured: np.ndarray | None = None,
    dropped: bool = False,
    formula: tuple[np.ndarray, np.ndarray] | None = None,
) -> SideBlocks:
    """A side's blocks with their rounding bounds (module docstring).

    Parameters
    ----------
    A, b, stray : ndarray, shapes (k, d, w), (k, d), (k,)
        From `gather`.
    values : ndarray, shape (k, w)
        The variables' values at the point in each factor's columns [m, rad] (0 unused).
    measured : ndarray, shape (k,), optional
        ``m_k = ||W_k||₂ max|z_k|``, the whitened magnitude of each measurement.
    dropped : bool
        The side is GTSAM's ``sparseJacobian_``: an entry read as 0 may be up to
        `SPARSE_JACOBIAN_DROP`.
    formula : (ndarray (k, d, w), ndarray (k, d)), optional
        Further bounds on each entry of A's and b's error from the side's formula (a
        cancellation).
    """
    column = np.sqrt((A**2).sum(axis=1, keepdims=True))  # (k, 1, w)
    dA = np.broadcast_to(GAMMA_J * column, A.shape).copy()
    sens = np.einsum("kdw,kw->kd", np.abs(A), np.abs(values))
    mag = np.linalg.norm(b, axis=1) + np.linalg.norm(sens, axis=1)
    if measured is not None:
        mag = mag + np.asarray(measured, dtype=float)
    rho = np.broadcast_to(GAMMA * mag[:, None], b.shape).copy()
    if dropped:
        dA += np.where(A == 0.0, SPARSE_JACOBIAN_DROP, 0.0)
        rho += np.where(b == 0.0, SPARSE_JACOBIAN_DROP, 0.0)
    if formula is not None:
        dA += formula[0]
        rho += formula[1]
    return SideBlocks(A, b, stray, dA, rho)


def normal_bounds(side: SideBlocks) -> tuple[np.ndarray, np.ndarray]:
    """``(δH (k, w, w), δg (k, w))``: the bounds on the rounding of a side's ``H_k, g_k``."""
    A, dA, b, rho = np.abs(side.A), side.A_rounding, np.abs(side.b), side.b_rounding
    gd = gamma(side.A.shape[1])
    big = A + dA
    dH = np.einsum("kri,krj->kij", dA, A)
    dH = dH + np.swapaxes(dH, 1, 2) + np.einsum("kri,krj->kij", dA, dA)
    dH += gd * np.einsum("kri,krj->kij", big, big)
    dg = np.einsum("kri,kr->ki", dA, b + rho) + np.einsum("kri,kr->ki", A, rho)
    dg += gd * np.einsum("kri,kr->ki", big, b + rho)
    return dH, dg


@dataclass(frozen=True, eq=False)
class BlockComparison:
    """Two sides' blocks of one factor kind, and each factor's differences over the bound."""

    H: tuple[np.ndarray, np.ndarray]
    """``A_kᵀA_k`` of each side, (k, w, w)."""
    g: tuple[np.ndarray, np.ndarray]
    """``A_kᵀb_k`` of each side, (k, w)."""
    information: np.ndarray
    """``max |H_a - H_b| / (δH_a + δH_b)`` per factor (k,); 0 where both are exactly equal,
    inf where they differ and the bound is 0; NaN when either is not finite."""
    gradient: np.ndarray
    """The same for ``g`` (k,)."""
    structure: np.ndarray
    """The first side's squared entries outside each factor's columns (k,): 0 or fails."""

    @property
    def worst(self) -> np.ndarray:
        """Per factor the larger ratio, inf for any structure; NaN propagates."""
        stray = np.where(self.structure > 0, np.inf, 0.0)
        out = np.fmax(np.fmax(self.information, self.gradient), stray)
        nan = np.isnan(self.information + self.gradient + self.structure)
        return np.where(nan, np.nan, out)

    @property
    def within(self) -> np.ndarray:
        """Factors within the bound (k,) bool (NaN is not)."""
        return np.asarray(self.worst <= 1.0)


def compare_blocks(a: SideBlocks, b: SideBlocks) -> BlockComparison:
    """Each factor of ``a`` against ``b`` (module docstring)."""
    H = tuple(np.einsum("kri,krj->kij", s.A, s.A) for s in (a, b))
    g = tuple(np.einsum("kri,kr->ki", s.A, s.b) for s in (a, b))
    dH_a, dg_a = normal_bounds(a)
    dH_b, dg_b = normal_bounds(b)
    info = _ratio(H[0] - H[1], dH_a + dH_b, (1, 2))
    grad = _ratio(g[0] - g[1], dg_a + dg_b, (1,))
    return BlockComparison((H[0], H[1]), (g[0], g[1]), info, grad, a.stray)


def _ratio(diff: np.ndarray, bound: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
    """``max |diff| / bound`` over ``axes``: 0/0 is 0, x/0 inf, NaN kept."""
    diff = np.abs(diff)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(diff == 0.0, 0.0, diff / bound)
    r = np.where(np.isnan(diff) | np.isnan(bound), np.nan, r)
    if r.size == 0:
        return np.zeros(r.shape[0])
    nan = np.isnan(r).any(axis=axes)
    return np.where(nan, np.nan, np.nanmax(np.nan_to_num(r, nan=0.0), axis=axes))


@dataclass(frozen=True, eq=False)
class Verdicts:
    """Each factor's verdict in one kind: within the bound, named, or failed."""

    ratio: np.ndarray
    """The exact comparison's larger ratio per factor (k,) (`BlockComparison.worst`)."""
    named: np.ndarray
    """Beyond the bound, explained by the reference's own formula (k,) bool."""
    failed: np.ndarray
    """Beyond the bound and not named (k,) bool (NaN fails)."""


def verdicts(exact: BlockComparison, formula: BlockComparison | None = None) -> Verdicts:
    """Per factor: within `exact`'s bound, else named when `formula` (the side with the
    reference's formula against the reference) is within its bound, else failed."""
    ratio = exact.worst
    beyond = ~exact.within
    named = beyond & formula.within if formula is not None else np.zeros_like(beyond)
    return Verdicts(ratio, named, beyond & ~named)


def criterion(
    name: str, figure: np.ndarray, v: Verdicts, where: str, named_as: str, what: str
) -> Criterion:
    """One kind's criterion over one figure (``information``, ``gradient``): its worst
    factor's ratio against 1, named when every factor beyond is named.

    ``where`` names the worst factor (``relative-pose factor 3 (4, 5)``); ``named_as`` what
    explains a named factor; ``what`` what the bound is derived from.
    """
    n = figure.size
    beyond = ~(figure <= 1.0)
    failing = beyond & ~v.named
    n_named = int(np.count_nonzero(beyond & v.named))
    n_failed = int(np.count_nonzero(failing))
    detail = f"difference / rounding bound ({what}); {where}"
    if n_named:
        detail += f"; {n_named} of {n} named: {named_as}"
    if n_failed:
        detail += f"; {n_failed} of {n} beyond the bound"
    value = worst_of(figure, failing if n_failed else None)
    accepted = None if not n_named else n_failed == 0
    return Criterion(name, value, 1.0, "", detail, accepted=accepted)


def worst_of(figure: np.ndarray, among: np.ndarray | None = None) -> float:
    """The largest entry of ``figure`` (NaN first), over ``among`` when given; 0 if empty."""
    if figure.size == 0:
        return 0.0
    pick = figure if among is None else np.where(among, figure, -np.inf)
    if np.isnan(pick).any():
        return float("nan")
    return float(pick.max())


def worst_index(figure: np.ndarray, among: np.ndarray | None = None) -> int:
    """Index of `worst_of`'s factor."""
    pick = figure if among is None else np.where(among, figure, -np.inf)
    nan = np.isnan(pick)
    return int(np.flatnonzero(nan)[0]) if nan.any() else int(np.argmax(pick))
