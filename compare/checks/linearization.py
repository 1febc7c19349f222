"""Per-factor linearization check: native's rows vs GTSAM's `JacobianFactor` blocks.

Native whitens with the symmetric Σ^{-1/2}, GTSAM with a Cholesky factor, so the raw
rows differ whenever Σ is not diagonal. What both must share is each factor's
contribution to the normal equations, invariant to the square root (Wᵀ W = Σ⁻¹ either way)::

    H_i = A_iᵀ A_i = H_iᵀ Σ_i⁻¹ H_i          (4×4 over the factor's columns)
    g_i = A_iᵀ b_i = H_iᵀ Σ_i⁻¹ (z_i - h_i)   (4,)

Factor ``f`` in measurement order (prior, odometry, observations) owns native rows
``2f, 2f+1``. For each factor the check computes (``tol = linearization_rel``)::

    information   max|H_a - H_b| / s_H                       s_H = max|H_b|
    gradient      max|g_a - g_b| / (sqrt(s_H) max(max|b_b|, 1))
    structure     (sum of a's squared row entries outside the factor's columns) / s_H

``b`` is in whitened units (standard deviations), so the floor of 1 keeps a factor with an
exactly-met measurement (residual 0) from turning rounding into a relative error.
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

from ..tolerances import Tolerances
from .agreement import Check, Criterion, json_float

ROUNDING_FACTOR = 8.0
"""Multiple of the measurement's own rounding (`rhs_rounding`) that a gradient difference
may reach before it counts: computing ``z - h`` and wrapping it each round once at the
magnitude of ``z``; 8 leaves room for the Jacobian product."""

SCALE_FLOOR = 1e-300
"""Guards the relative errors of an all-zero factor block against 0/0."""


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
    """Largest of the information, gradient and structure errors of this factor."""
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
            f"{self.name}: relative error {self.relative_error:.2e}, "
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
    """Factors beyond tolerance per type (``prior``, ``odometry``, ``landmark``)."""
    mismatches: tuple[FactorMismatch, ...]
    """The first factors beyond tolerance, in measurement order."""

    @property
    def n_mismatched(self) -> int:
        """Factors beyond tolerance in all."""
        return sum(self.mismatched_by_kind.values())

    def pretty_str(self) -> str:
        """A readable table, the mismatch count per type, then the first mismatching factors."""
        lines = self._header("DISAGREE", "linearization")
        if self.n_mismatched:
            counts = ", ".join(f"{k} {n}" for k, n in self.mismatched_by_kind.items() if n)
            lines.append(f"  factors beyond tolerance: {counts}; first {len(self.mismatches)}:")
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
        Uses ``linearization_rel``.
    labels : (str, str)
        Names of the two sides for the table.
    max_listed : int
        How many mismatching factors to keep with their blocks.
    rounding : ndarray, shape (n,), optional
        Per factor, the rounding its whitened right-hand side carries from the magnitude of
        its measurement (`rhs_rounding`): a gradient difference within `ROUNDING_FACTOR`
        times ``rounding · ‖Aᵢ‖`` is rounding, not a mismatch (a bearing stored as
        b + 2π·10⁵ carries ~1e-10 rad of it). None: no allowance.

    Returns
    -------
    LinearizationCheck
    """
    tol = Tolerances() if tol is None else tol
    limit = tol.linearization_rel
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
    e = _factor_errors(A, b, reference, columns, rounding)
    worst = np.fmax(np.fmax(e.info, e.grad), e.stray_rel)
    worst = np.where(np.isnan(e.info + e.grad + e.stray_rel), np.nan, worst)
    bad = np.flatnonzero(~(worst <= limit))

    kind = np.asarray(reference.kind).astype(str)
    criteria = (
        Criterion("factor count", 0.0, 0.0, "", f"{n_ref} factors on both sides"),
        _criterion("information AᵢᵀAᵢ", e.info, limit, reference),
        _criterion("gradient Aᵢᵀbᵢ", e.grad, limit, reference),
        _criterion(
            "structure", e.stray_rel, limit, reference, "entries outside the factor's columns"
        ),
    )
    by_kind = {k: int(np.count_nonzero(kind[bad] == k)) for k in FACTOR_KINDS}
    mismatches = tuple(_mismatch(reference, columns, e, worst, int(f)) for f in bad[:max_listed])
    return LinearizationCheck(labels[0], labels[1], criteria, by_kind, mismatches)


def _mismatch(
    reference: Any, columns: np.ndarray, e: _FactorErrors, worst: np.ndarray, f: int
) -> FactorMismatch:
    """Factor ``f`` of the reference as a `FactorMismatch` with both sides' blocks."""
    return FactorMismatch(
        kind=str(reference.kind[f]),
        index=int(reference.index[f]),
        pose_id=int(reference.pose_id[f]),
        other_id=int(reference.other_id[f]),
        columns=columns[f].copy(),
        relative_error=float(worst[f]),
        information_a=e.info_a[f],
        information_b=e.info_b[f],
        gradient_a=e.grad_a[f],
        gradient_b=e.grad_b[f],
        stray=float(e.stray[f]),
    )


@dataclass(frozen=True)
class _FactorErrors:
    """Per-factor blocks of both sides and their relative errors (`compare_linearization`)."""

    info_a: np.ndarray
    info_b: np.ndarray
    grad_a: np.ndarray
    grad_b: np.ndarray
    stray: np.ndarray
    info: np.ndarray
    grad: np.ndarray
    stray_rel: np.ndarray


def _factor_errors(
    A: scipy.sparse.csr_array,
    b: np.ndarray,
    reference: Any,
    columns: np.ndarray,
    rounding: np.ndarray | None,
) -> _FactorErrors:
    """Each factor's AᵢᵀAᵢ, Aᵢᵀbᵢ on both sides and the errors of the module docstring."""
    n_ref = columns.shape[0]
    used = columns >= 0
    rows = 2 * np.arange(n_ref)[:, None, None] + np.arange(2)[None, :, None]  # (n, 2, 1)
    cols = np.where(used, columns, 0)[:, None, :]  # (n, 1, 4)
    rows, cols = np.broadcast_arrays(rows, cols)
    blocks_a = np.asarray(A[rows.ravel(), cols.ravel()]).reshape(n_ref, 2, 4)
    blocks_a = np.where(used[:, None, :], blocks_a, 0.0)
    rhs_a = b.reshape(n_ref, 2)
    row_sq = np.asarray(A.multiply(A).sum(axis=1)).reshape(n_ref, 2).sum(axis=1)
    stray = np.maximum(row_sq - (blocks_a**2).sum(axis=(1, 2)), 0.0)

    blocks_b = np.asarray(reference.jacobians, dtype=float)
    rhs_b = np.asarray(reference.rhs, dtype=float)
    info_a, grad_a = _normal_blocks(blocks_a, rhs_a)
    info_b, grad_b = _normal_blocks(blocks_b, rhs_b)

    h_scale = np.maximum(np.abs(info_b).max(axis=(1, 2)), SCALE_FLOOR)
    g_scale = np.sqrt(h_scale) * np.maximum(np.abs(rhs_b).max(axis=1), 1.0)
    err_info = np.abs(info_a - info_b).max(axis=(1, 2)) / h_scale
    grad_diff = np.abs(grad_a - grad_b).max(axis=1)
    if rounding is not None:
        allowance = ROUNDING_FACTOR * np.asarray(rounding, dtype=float)
        allowance = allowance * np.sqrt((blocks_b**2).sum(axis=(1, 2)))
        grad_diff = np.maximum(grad_diff - allowance, 0.0)
    err_grad = grad_diff / g_scale
    # Rounding leaves ~1e-16 relative in row_sq - extracted; count only real stray entries.
    err_stray = np.where(stray > 1e-12 * row_sq, stray / h_scale, 0.0)
    return _FactorErrors(info_a, info_b, grad_a, grad_b, stray, err_info, err_grad, err_stray)


def _normal_blocks(jacobians: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(AᵢᵀAᵢ (n, 4, 4), Aᵢᵀbᵢ (n, 4))`` of every factor."""
    return (
        np.einsum("nri,nrj->nij", jacobians, jacobians),
        np.einsum("nri,nr->ni", jacobians, rhs),
    )


def _criterion(
    name: str, errors: np.ndarray, limit: float, reference: Any, what: str = "relative"
) -> Criterion:
    """Worst factor of ``errors`` (NaN first) as a criterion with its name in the detail."""
    nan = np.isnan(errors)
    f = int(np.flatnonzero(nan)[0]) if nan.any() else int(np.argmax(errors))
    if errors[f] == 0.0:  # every factor exactly equal
        return Criterion(name, 0.0, limit, "", f"{what}; exact on all {errors.size} factors")
    n_bad = int(np.count_nonzero(~(errors <= limit)))
    return Criterion(
        name,
        float(errors[f]),
        limit,
        "",
        f"{what}; worst {reference.kind[f]} factor {int(reference.index[f])} "
        f"(pose {int(reference.pose_id[f])}, other {int(reference.other_id[f])}); "
        f"{n_bad} of {errors.size} beyond tolerance",
    )


def rhs_rounding(dataset: Dataset, prior: PriorWeight = "unit") -> np.ndarray:
    """Per factor (measurement order), the rounding of its whitened residual that the
    magnitude of its measurement alone causes: ``eps · max|zᵢ| · ‖Wᵢ‖₂``.

    Differences of that size between two correct implementations are rounding: a bearing
    stored unwrapped as 1e6 rad is known to ~1e-10 rad only. Shape (1 + n_odometry +
    n_observations,); the prior (z = 0) has none.
    """
    eps = np.finfo(float).eps
    w_odom = float(np.linalg.norm(sqrt_information(dataset.sigma_odom), 2))
    w_lm = float(np.linalg.norm(sqrt_information(dataset.sigma_landmark), 2))
    odom = eps * np.abs(dataset.odom).max(axis=1, initial=0.0) * w_odom
    obs = eps * np.abs(dataset.measurements).max(axis=1, initial=0.0) * w_lm
    del prior  # the prior's measurement is 0 whatever its weight
    return np.concatenate([[0.0], odom, obs])
