"""Marginal covariances: native's blocks (`native.solvers.marginals`) against GTSAM's.

Both sides hand over `native.schema.results.MarginalBlocks` (or (k, w, w) arrays);
`compare_marginals` judges them block by block relative to the covariance itself, and
`native_against_gtsam` computes both sides for `compare.checks.matrix.run_matrix`::

    e = ||Σ_b^{-1/2} Σ_a Σ_b^{-1/2} - I||_2 = max_i |eig_i(Σ_b⁻¹ Σ_a) - 1|
        the largest relative change of the variance along any direction (unit-free: a
        pose's (x, y, θ) block is judged as a whole)
    e <= 2 mu                                  mu: the first-order bound on the relative
                                               error of a diagonal block of (AᵀA)⁻¹ computed
                                               by a backward-stable Cholesky
                                               (`compare.checks.solve_bounds`); both sides'
                                               errors add

Each block's bound is derived from native's factor of the ``A`` the blocks were computed
from, componentwise (`compare.checks.solve_bounds.block_relative_bounds`: the block's own
columns of ``(AᵀA)⁻¹`` through ``|Rᵀ||R|``, at most the normwise ``mu`` of its column count,
growth and scaled condition number); GTSAM eliminates the same ``AᵀA`` in its own (COLAMD)
order, whose factor is taken to grow alike. No figure is measured.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse

import slam_gtsam
from native.schema.dataset import Dataset, Result
from native.schema.layout import StateLayout
from native.solvers.gauss_newton import LinearizeFn
from native.solvers.marginals import native_marginals
from slam_gtsam import GtsamConfig

from ..tolerances import Tolerances
from .agreement import Check, Criterion
from .iterations import heading_hold_rho
from .solve_bounds import block_relative_bounds, conditioned


@dataclass(frozen=True)
class BlockMismatch:
    """One variable whose marginal blocks differ."""

    kind: str
    """``pose`` or ``landmark``."""
    index: int
    """The variable's index within its kind."""
    relative_error: float
    """``||Σ_b^{-1/2} Σ_a Σ_b^{-1/2} - I||_2`` (module docstring)."""
    block_a: np.ndarray
    """The first side's block (native), shape (w, w) [m², rad²]."""
    block_b: np.ndarray
    """The reference's block (GTSAM), shape (w, w)."""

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
    system: scipy.sparse.sparray | None = None,
    layout: StateLayout | None = None,
    limits: tuple[np.ndarray, np.ndarray] | None = None,
    model: tuple[float, str] = (0.0, ""),
) -> MarginalCheck:
    """Compare marginal blocks block by block, relative to the reference covariance.

    Parameters
    ----------
    a, b : MarginalBlocks or slam_gtsam.MarginalBlocks
        Blocks of the same variables (``pose_ids``, ``poses``, ``landmark_ids``,
        ``landmarks``); ``b`` is the reference.
    tol : Tolerances, optional
        Unused: the tolerance is derived (module docstring).
    labels : (str, str)
        Names of the two sides for the table.
    max_listed : int
        How many mismatching blocks to keep.
    system : sparse array, shape (m, n), optional
        The whitened ``A`` whose ``(AᵀA)⁻¹`` the blocks are of: the tolerances' source.
    layout : StateLayout, optional
        The course's column layout of ``system``: with it each block gets its own
        (componentwise) tolerance, without it every block the normwise ``2 mu``.
    limits : (ndarray, ndarray), optional
        Per pose and per landmark block, the tolerance, already derived (pose graphs,
        `compare.checks.pose_graph_depth.marginal_figures`).
    model : (float, str)
        A bound on the relative difference of the two sides' covariances that their models
        make (GTSAM's heading hold on the course), added to every block's tolerance, and
        what it is.

    Returns
    -------
    MarginalCheck

    Raises
    ------
    ValueError
        When the two sets are not of the same variables, or neither ``system`` nor
        ``limits`` is given.
    """
    del tol
    if not (
        np.array_equal(a.pose_ids, b.pose_ids) and np.array_equal(a.landmark_ids, b.landmark_ids)
    ):
        raise ValueError("marginal blocks of different variables cannot be compared")
    if limits is None:
        if system is None:
            raise ValueError("marginals: the system or the limits are needed for a tolerance")
        limits, source = derived_limits(system, a.pose_ids, a.landmark_ids, layout)
    else:
        source = "2 x each block's componentwise rounding bound (given)"
    if model[0]:
        limits = (limits[0] + model[0], limits[1] + model[0])
        source = f"{source}; plus {model[0]:.1e} for {model[1]}"
    criteria = []
    mismatches: list[BlockMismatch] = []
    for kind, ids, blocks_a, blocks_b, limit in (
        ("pose", a.pose_ids, a.poses, b.poses, limits[0]),
        ("landmark", a.landmark_ids, a.landmarks, b.landmarks, limits[1]),
    ):
        row, found = _judge_blocks(kind, ids, blocks_a, blocks_b, limit, source)
        criteria.append(row)
        mismatches += found
    n_bad = len(mismatches)
    return MarginalCheck(
        labels[0], labels[1], tuple(criteria), tuple(mismatches[:max_listed]), n_bad
    )


def _judge_blocks(
    kind: str,
    ids: np.ndarray,
    blocks_a: np.ndarray,
    blocks_b: np.ndarray,
    limit: np.ndarray,
    source: str,
) -> tuple[Criterion, list[BlockMismatch]]:
    """One kind's criterion (its worst block against its tolerance) and its mismatches."""
    rel = block_relative_error(blocks_a, blocks_b)
    if rel.size == 0:
        return Criterion(f"{kind} marginals", 0.0, 0.0, "", "none"), []
    worst = worst_block(rel, limit)
    bad = np.flatnonzero(~(rel <= limit))
    row = Criterion(
        f"{kind} marginals",
        float(rel[worst]),
        float(limit[worst]),
        "",
        f"relative to the covariance, worst {kind} {int(ids[worst])} of {ids.size} "
        f"compared; {bad.size} beyond tolerance; tolerance {source}",
    )
    found = [
        BlockMismatch(kind, int(ids[i]), float(rel[i]), blocks_a[i].copy(), blocks_b[i].copy())
        for i in bad
    ]
    return row, found


def derived_limits(
    system: scipy.sparse.sparray,
    pose_ids: np.ndarray,
    landmark_ids: np.ndarray,
    layout: StateLayout | None,
) -> tuple[tuple[np.ndarray, np.ndarray], str]:
    """Per block, ``2 x`` its rounding bound (both sides; `solve_bounds`), and what it was
    derived from: componentwise per block with the course's ``layout``, else ``2 mu``."""
    c = conditioned(system)
    if layout is None:
        limit = 2.0 * c.bound.relative
        return (
            (np.full(len(pose_ids), limit), np.full(len(landmark_ids), limit)),
            f"2 mu, both sides' rounding; {c.bound.describe()}",
        )
    blocks = [np.arange(c.H.shape[0])[layout.pose_slice(int(i))] for i in pose_ids]
    blocks += [np.arange(c.H.shape[0])[layout.landmark_slice(int(j))] for j in landmark_ids]
    mu = 2.0 * block_relative_bounds(c, blocks)[0]
    p = len(pose_ids)
    return (mu[:p], mu[p:]), (
        "2 x the block's componentwise rounding bound (both sides; block_relative_bounds, "
        f"at most 2 mu = {2 * c.bound.relative:.1e}); {c.bound.describe()}"
    )


def worst_block(rel: np.ndarray, limit: np.ndarray) -> int:
    """The block with the largest error against its tolerance (NaN first)."""
    nan = np.isnan(rel) | np.isnan(limit)
    if nan.any():
        return int(np.flatnonzero(nan)[0])
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(limit > 0, rel / limit, np.where(rel > 0, np.inf, 0.0))
    return int(np.argmax(ratio))


def block_relative_error(blocks_a: np.ndarray, blocks_b: np.ndarray) -> np.ndarray:
    """``||Σ_b^{-1/2} Σ_a Σ_b^{-1/2} - I||_2`` per block; shape (k,) for (k, w, w) inputs.

    NaN where either block is not finite or ``Σ_b`` is not positive definite; 0 where both
    are zero (a variable that is no unknown).
    """
    blocks_a = np.asarray(blocks_a, dtype=float)
    blocks_b = np.asarray(blocks_b, dtype=float)
    out = np.full(blocks_a.shape[0], np.nan)
    finite = np.isfinite(blocks_a).all(axis=(1, 2)) & np.isfinite(blocks_b).all(axis=(1, 2))
    if not finite.any():
        return out
    sym_b = 0.5 * (blocks_b[finite] + np.swapaxes(blocks_b[finite], 1, 2))
    w, V = np.linalg.eigh(sym_b)
    ok = np.asarray((w > 0).all(axis=1))
    root = np.where(w > 0, w, np.nan) ** -0.5
    inv_sqrt = V @ (root[:, :, None] * np.swapaxes(V, 1, 2))
    sym_a = 0.5 * (blocks_a[finite] + np.swapaxes(blocks_a[finite], 1, 2))
    M = inv_sqrt @ sym_a @ inv_sqrt
    eig = np.linalg.eigvalsh(np.where(ok[:, None, None], M, 0.0))
    rel = np.abs(eig - 1.0).max(axis=1)
    out[np.flatnonzero(finite)] = np.where(ok, rel, np.nan)
    fixed = (blocks_a == 0).all(axis=(1, 2)) & (blocks_b == 0).all(axis=(1, 2))
    out[fixed] = 0.0  # a variable that is no unknown (a fixed gauge's pose 0): no covariance
    return out


def spaced_ids(n: int, count: int) -> np.ndarray:
    """Up to ``count`` evenly spaced indices in ``[0, n)``, first and last included; int64."""
    if count >= n:
        return np.arange(n, dtype=np.int64)
    if count <= 0:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.linspace(0, n - 1, count).round().astype(np.int64))


def native_against_gtsam(
    dataset: Dataset,
    native_result: Result,
    system: tuple[scipy.sparse.csr_array, np.ndarray] | None,
    linearize_fn: LinearizeFn,
    gtsam_result: Result,
    config: GtsamConfig,
    count: int,
    tol: Tolerances,
    skipped: list[str],
    graph: Callable[..., slam_gtsam.FactorGraph],
) -> MarginalCheck | None:
    """Native blocks from AᵀA at its solution vs GTSAM's ``Marginals`` at the same point.

    One point for both sides, as for pose graphs (`compare.checks.pose_graph_depth`): the
    estimates are judged by the agreement rule, this check is of the covariance computation.

    The linear model's A does not depend on the state, so the shared ``system`` is reused;
    otherwise ``linearize_fn`` gives A at the solution. A native ``AᵀA`` that cannot be
    factorized is a skipped check (None). ``graph(heading_sigma=..., odometry_heading_sigma=
    ...)`` is GTSAM's graph of the dataset with the prior of ``config``.
    """
    pose_ids = spaced_ids(dataset.n_poses, count)
    landmark_ids = spaced_ids(dataset.n_landmarks, count)
    if system is not None:
        A = system[0]
    else:
        A, _ = linearize_fn(dataset, native_result.state, prior=config.prior)
    try:
        # A singular AᵀA (a faulty native side) warns, then returns garbage: a failure.
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            native = native_marginals(A, dataset.layout, pose_ids, landmark_ids)
    except (RuntimeError, ValueError, Warning) as exc:
        skipped.append(f"marginals of {native_result.label}: {' '.join(str(exc).split())}")
        return None
    reference = slam_gtsam.marginals(
        dataset,
        native_result.state,
        pose_ids,
        landmark_ids,
        config.prior,
        heading_sigma=config.heading_sigma,
        odometry_heading_sigma=config.odometry_heading_sigma,
        graph=graph(
            heading_sigma=config.heading_sigma,
            odometry_heading_sigma=config.odometry_heading_sigma,
        ),
    )
    hold = (0.0, "")
    if dataset.model == "bearing_range":
        rho = heading_hold_rho(dataset, native_result.state, config.heading_sigma)
        why = f"GTSAM's heading hold (σθ {config.heading_sigma:g} rad, heading_hold_rho)"
        hold = (rho / (1.0 - rho) if rho < 1.0 else math.inf, why)
    return compare_marginals(
        native,
        reference,
        tol,
        labels=(native_result.label, gtsam_result.label),
        system=A,
        layout=dataset.layout,
        model=hold,
    )
