"""Per-factor linearization check: native's rows vs GTSAM's `JacobianFactor` blocks.

Native whitens with the symmetric Σ^{-1/2}, GTSAM with a Cholesky factor, so the raw
rows differ whenever Σ is not diagonal. What both must share is each factor's
contribution to the normal equations, invariant to the square root (Wᵀ W = Σ⁻¹ either way)::

    H_i = A_iᵀ A_i = H_iᵀ Σ_i⁻¹ H_i          (4×4 over the factor's columns)
    g_i = A_iᵀ b_i = H_iᵀ Σ_i⁻¹ (z_i - h_i)   (4,)

Factor ``f`` in measurement order (prior, odometry, observations) owns native rows
``2f, 2f+1``; the blocks are compared by `compare.checks.factor_linearization`, the rule
the pose graphs share::

    information   max|H_a - H_b| / (δH_a + δH_b)     δH: each side's rounding bound
    gradient      max|g_a - g_b| / (δg_a + δg_b)
    structure     a's squared row entries outside the factor's columns (none pass)

A factor agrees when both ratios are <= 1. The course has no approximate formula on either
side, so nothing is named: a factor beyond the bound fails.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse

from native.course.linear_system import PriorWeight
from native.course.noise import sqrt_information
from native.schema.dataset import Dataset
from native.schema.results import FACTOR_KINDS

from ..problem import FactorBlock, FactorKind
from ..tolerances import Tolerances
from . import factor_linearization as fl
from .agreement import Check, Criterion, json_float


@dataclass(frozen=True)
class FactorMismatch:
    """One factor whose information blocks differ between the two sides."""

    kind: str
    """``prior``, ``odometry`` or ``landmark``."""
    index: int
    """Index within its kind (odometry t, observation row of the file)."""
    pose_id: int
    """First pose of the factor (the prior's 0, odometry's t, the observing pose)."""
    other_id: int
    """Pose t+1 for odometry, the landmark for an observation, -1 for the prior."""
    columns: np.ndarray
    """The factor's state columns, int64 (4,), -1 where unused."""
    relative_error: float
    """Largest of this factor's differences over their rounding bounds (inf for structure)."""
    information_a: np.ndarray
    """AᵢᵀAᵢ of the first side (native), shape (4, 4)."""
    information_b: np.ndarray
    """AᵢᵀAᵢ of the reference (GTSAM), shape (4, 4)."""
    gradient_a: np.ndarray
    """Aᵢᵀbᵢ of the first side, shape (4,)."""
    gradient_b: np.ndarray
    """Aᵢᵀbᵢ of the reference, shape (4,)."""
    stray: float
    """Sum of the first side's squared entries in this factor's rows outside `columns`."""

    @property
    def name(self) -> str:
        """``landmark 17 (pose 3, landmark 5)`` and the like."""
        if self.kind == "prior":
            return "prior (pose 0)"
        if self.kind == "odometry":
            return f"odometry {self.index} (pose {self.pose_id} -> {self.other_id})"
        return f"landmark {self.index} (pose {self.pose_id}, landmark {self.other_id})"

    def describe(self) -> str:
        """Several lines: the factor, then both blocks over its used columns."""
        used = self.columns >= 0
        fmt = {"float_kind": lambda v: f"{v: .6g}"}
        h_a = np.array2string(self.information_a[np.ix_(used, used)], formatter=fmt)
        h_b = np.array2string(self.information_b[np.ix_(used, used)], formatter=fmt)
        g_a = np.array2string(self.gradient_a[used], formatter=fmt)
        g_b = np.array2string(self.gradient_b[used], formatter=fmt)
        lines = [
            f"{self.name}: {self.relative_error:.2e} of the rounding bound, "
            f"columns {self.columns[used].tolist()}",
            "  AᵢᵀAᵢ a " + h_a.replace("\n", "\n          "),
            "  AᵢᵀAᵢ b " + h_b.replace("\n", "\n          "),
            f"  Aᵢᵀbᵢ a {g_a}",
            f"  Aᵢᵀbᵢ b {g_b}",
        ]
        if self.stray > 0:
            lines.append(f"  a has entries outside these columns (sum of squares {self.stray:.3g})")
        return "\n".join(lines)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "kind": self.kind,
            "index": self.index,
            "pose_id": self.pose_id,
            "other_id": self.other_id,
            "columns": self.columns.tolist(),
            "relative_error": json_float(self.relative_error),
            "information_a": self.information_a.tolist(),
            "information_b": self.information_b.tolist(),
            "gradient_a": self.gradient_a.tolist(),
            "gradient_b": self.gradient_b.tolist(),
            "stray": float(self.stray),
        }


@dataclass(frozen=True)
class LinearizationCheck(Check):
    """Agreement of the per-factor information contributions of two linearizations."""

    a_label: str
    """What the first side is (``native``)."""
    b_label: str
    """What the reference is (``gtsam``)."""
    criteria: tuple[Criterion, ...]
    """Factor count, information, gradient, structure."""
    mismatched_by_kind: dict[str, int]
    """Factors beyond the rounding bound per type (``prior``, ``odometry``, ``landmark``)."""
    mismatches: tuple[FactorMismatch, ...]
    """The first factors beyond the rounding bound, in measurement order."""

    @property
    def n_mismatched(self) -> int:
        """Factors beyond the rounding bound in all."""
        return sum(self.mismatched_by_kind.values())

    def pretty_str(self) -> str:
        """A readable table, the mismatch count per type, then the first mismatching factors."""
        lines = self._header("DISAGREE", "linearization")
        if self.n_mismatched:
            counts = ", ".join(f"{k} {n}" for k, n in self.mismatched_by_kind.items() if n)
            lines.append(
                f"  factors beyond the rounding bound: {counts}; first {len(self.mismatches)}:"
            )
            lines += ["  " + m.describe().replace("\n", "\n  ") for m in self.mismatches]
        return "\n".join(lines)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            **self._json_head(),
            "mismatched_by_kind": dict(self.mismatched_by_kind),
            "mismatches": [m.to_json_dict() for m in self.mismatches],
        }


def compare_linearization(
    A: scipy.sparse.sparray,
    b: np.ndarray,
    reference: Any,
    tol: Tolerances | None = None,
    *,
    labels: tuple[str, str] = ("native", "gtsam"),
    max_listed: int = 5,
    rounding: np.ndarray | None = None,
    state: np.ndarray | None = None,
) -> LinearizationCheck:
    """Compare a whitened system ``A, b`` factor by factor with reference factor blocks.

    Parameters
    ----------
    A : scipy sparse array, shape (M, N)
        The first side's whitened Jacobian, rows in measurement order (2 per factor).
    b : ndarray, shape (M,)
        Its whitened right-hand side ``W (z - h(x))``.
    reference : slam_gtsam.FactorBlocks
        The reference linearization at the same point: arrays ``kind``, ``index``,
        ``pose_id``, ``other_id`` (n,), ``columns`` (n, 4), ``jacobians`` (n, 2, 4),
        ``rhs`` (n, 2), in measurement order.
    tol : Tolerances, optional
        Unused: the bound is derived (`compare.checks.factor_linearization`).
    labels : (str, str)
        Names of the two sides for the table.
    max_listed : int
        How many mismatching factors to keep with their blocks.
    rounding : ndarray, shape (n,), optional
        Per factor, its measurement's whitened magnitude ``||W||₂ max|z|`` (`rhs_rounding`):
        the residual is rounded at that magnitude (a bearing stored as b + 2π·10⁵ carries
        ~1e-10 rad). None: 0.
    state : ndarray, shape (N,), optional
        The point both sides were linearized at (native's state order): the residual's
        rounding grows with ``|A| |x|``. None: 0 (a stricter bound).

    Returns
    -------
    LinearizationCheck
    """
    del tol
    A = scipy.sparse.csr_array(A)
    b = np.asarray(b, dtype=float)
    n_ref = int(reference.kind.shape[0])
    n_rows = A.shape[0]
    if n_rows != 2 * n_ref or b.shape != (n_rows,):
        count = Criterion(
            "factor count",
            float(abs(n_rows / 2 - n_ref)),
            0.0,
            "",
            f"{labels[0]} has {n_rows} rows ({n_rows / 2:g} factors), {labels[1]} {n_ref} "
            "factors: rows cannot be matched to factors",
        )
        return LinearizationCheck(
            labels[0], labels[1], (count,), dict.fromkeys(FACTOR_KINDS, 0), ()
        )
    columns = np.asarray(reference.columns, dtype=np.int64)  # (n, 4)
    e = _factor_errors(A, b, reference, columns, rounding, state)
    v = fl.verdicts(e)
    bad = np.flatnonzero(v.failed)
    kind = np.asarray(reference.kind).astype(str)
    where = _where(reference, v.ratio)
    criteria = (
        Criterion("factor count", 0.0, 0.0, "", f"{n_ref} factors on both sides"),
        fl.criterion("information AᵢᵀAᵢ", e.information, v, where, "", BOUND),
        fl.criterion("gradient Aᵢᵀbᵢ", e.gradient, v, where, "", BOUND),
        Criterion(
            "structure",
            fl.worst_of(e.structure),
            0.0,
            "",
            "squares of entries outside the factor's columns: rounding creates none",
        ),
    )
    by_kind = {k: int(np.count_nonzero(kind[bad] == k)) for k in FACTOR_KINDS}
    mismatches = tuple(_mismatch(reference, columns, e, v.ratio, int(f)) for f in bad[:max_listed])
    return LinearizationCheck(labels[0], labels[1], criteria, by_kind, mismatches)


BOUND = "δH, δg from gamma_64 of each Jacobian column, the residual's rho and gamma_d"
"""What the bounds are derived from (`compare.checks.factor_linearization`)."""


def _where(reference: Any, ratio: np.ndarray) -> str:
    """``worst landmark factor 17 (pose 3, other 5)``."""
    if ratio.size == 0:
        return "no factors"
    f = fl.worst_index(ratio)
    return (
        f"worst {reference.kind[f]} factor {int(reference.index[f])} "
        f"(pose {int(reference.pose_id[f])}, other {int(reference.other_id[f])})"
    )


def _mismatch(
    reference: Any, columns: np.ndarray, e: fl.BlockComparison, worst: np.ndarray, f: int
) -> FactorMismatch:
    """Factor ``f`` of the reference as a `FactorMismatch` with both sides' blocks."""
    return FactorMismatch(
        kind=str(reference.kind[f]),
        index=int(reference.index[f]),
        pose_id=int(reference.pose_id[f]),
        other_id=int(reference.other_id[f]),
        columns=columns[f].copy(),
        relative_error=float(worst[f]),
        information_a=e.H[0][f],
        information_b=e.H[1][f],
        gradient_a=e.g[0][f],
        gradient_b=e.g[1][f],
        stray=float(e.structure[f]),
    )


PROBLEM_KINDS: dict[str, FactorKind] = {
    "prior": "prior",
    "odometry": "displacement",
    "landmark": "landmark",
}
"""Each course factor type as the problem model names it (an observation of either model is
``landmark`` here: both are 2 rows over a pose and a landmark)."""


def factor_blocks(kinds: np.ndarray) -> tuple[FactorBlock, ...]:
    """The problem model's row blocks of factors of types ``kinds`` (n,) in measurement
    order: one per run of equal types, 2 rows per factor."""
    change = np.flatnonzero(kinds[1:] != kinds[:-1]) + 1
    starts = np.concatenate([[0], change]).astype(int) if kinds.size else np.zeros(0, int)
    ends = np.concatenate([starts[1:], [kinds.size]]).astype(int)
    return tuple(
        FactorBlock(PROBLEM_KINDS[str(kinds[a])], int(e - a), int(2 * a), 2)
        for a, e in zip(starts, ends, strict=True)
    )


def _factor_errors(
    A: scipy.sparse.csr_array,
    b: np.ndarray,
    reference: Any,
    columns: np.ndarray,
    rounding: np.ndarray | None,
    state: np.ndarray | None,
) -> fl.BlockComparison:
    """Both sides' blocks of every factor, compared (`factor_linearization.compare_blocks`)."""
    n = columns.shape[0]
    coo = scipy.sparse.coo_array(A)
    triplets = (coo.row.astype(np.int64), coo.col.astype(np.int64), coo.data, b)
    parts = [
        fl.gather(*triplets, blk, columns[blk.first_row // 2 :][: blk.count])
        for blk in factor_blocks(np.asarray(reference.kind).astype(str))
    ]
    A_a, b_a, stray = (np.concatenate([p[i] for p in parts]) for i in range(3))
    used = columns >= 0
    x = np.zeros(columns.shape) if state is None else np.asarray(state, dtype=float)
    values = np.where(used, x[np.maximum(columns, 0)], 0.0) if state is not None else x
    measured = None if rounding is None else np.asarray(rounding, dtype=float)
    A_b = np.where(used[:, None, :], np.asarray(reference.jacobians, dtype=float), 0.0)
    b_b = np.asarray(reference.rhs, dtype=float)
    ours = fl.side_blocks(A_a, b_a, stray, values, measured=measured)
    theirs = fl.side_blocks(A_b, b_b, np.zeros(n), values, measured=measured, dropped=True)
    return fl.compare_blocks(ours, theirs)


def rhs_rounding(dataset: Dataset, prior: PriorWeight = "unit") -> np.ndarray:
    """Per factor (measurement order), its measurement's whitened magnitude
    ``||W_i||₂ max|z_i|``: the residual ``W (z - h)`` is rounded at that magnitude (a
    bearing stored unwrapped as 1e6 rad is known to ~1e-10 rad only), which
    `compare_linearization`'s bound carries. Shape (1 + n_odometry + n_observations,); the
    prior (z = 0) has none.
    """
    w_odom = float(np.linalg.norm(sqrt_information(dataset.sigma_odom), 2))
    w_lm = float(np.linalg.norm(sqrt_information(dataset.sigma_landmark), 2))
    odom = np.abs(dataset.odom).max(axis=1, initial=0.0) * w_odom
    obs = np.abs(dataset.measurements).max(axis=1, initial=0.0) * w_lm
    del prior  # the prior's measurement is 0 whatever its weight
    return np.concatenate([[0.0], odom, obs])
