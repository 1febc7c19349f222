"""Marginal covariances: native's 2×2 blocks (`native.solvers.marginals`) against GTSAM's.

Both sides hand over `native.schema.results.MarginalBlocks`; `compare_marginals` judges them
block by block, relative to each block's largest entry; `native_against_gtsam` computes both
sides for `compare.checks.matrix.run_matrix`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse

import slam_gtsam
from native.schema.dataset import Dataset, Result
from native.solvers.gauss_newton import LinearizeFn
from native.solvers.marginals import native_marginals
from slam_gtsam import GtsamConfig

from ..tolerances import Tolerances
from .agreement import Check, Criterion

SCALE_FLOOR = 1e-300
"""Guards the relative error of an all-zero block against 0/0."""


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
    """Native blocks from AᵀA at its own solution vs GTSAM's at its own solution.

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
        gtsam_result.state,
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
    return compare_marginals(
        native, reference, tol, labels=(native_result.label, gtsam_result.label)
    )
