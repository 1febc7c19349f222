"""Accuracy and timing summaries of solver results, as a plain-text table.

Backend-agnostic: anything that is a `native.schema.dataset.Result` (native or GTSAM) goes through
the same table, one row per result, labelled ``backend:method``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..schema.dataset import Dataset, Result
from ..timing import TimingStats


def rmse(estimate: np.ndarray, truth: np.ndarray) -> float:
    """Root-mean-square Euclidean distance between matching 2D points.

    Parameters
    ----------
    estimate, truth : ndarray, shape (n, 2)
        Points [m].

    Returns
    -------
    float
        ``sqrt(mean_i ||estimate_i - truth_i||^2)`` [m]; NaN for ``n = 0``.
    """
    estimate = np.asarray(estimate, dtype=float)
    truth = np.asarray(truth, dtype=float)
    if estimate.shape != truth.shape or estimate.ndim != 2 or estimate.shape[1] != 2:
        raise ValueError(f"expected two (n, 2) arrays, got {estimate.shape} and {truth.shape}")
    if estimate.shape[0] == 0:
        return float("nan")
    return float(np.sqrt(np.mean(np.sum((estimate - truth) ** 2, axis=1))))


@dataclass(frozen=True)
class SolveRow:
    """One row of the solve table."""

    label: str
    """``backend:method`` of the result."""
    timing: TimingStats
    """Solve time over the repeats [s] (excludes building the system)."""
    factor_nnz: int | None
    """Non-zeros of the triangular factor, if the method has one."""
    cost: float
    """Final cost Σ‖whitened residual‖²."""
    rmse_poses: float
    """RMSE of the trajectory against ground truth [m]."""
    rmse_landmarks: float
    """RMSE of the landmarks against ground truth [m]."""


def solve_rows(
    dataset: Dataset, results: Sequence[Result], seconds_by_label: Mapping[str, Sequence[float]]
) -> list[SolveRow]:
    """Rows of the solve table, in the order of ``results``.

    Parameters
    ----------
    dataset : Dataset
        Supplies the ground truth.
    results : sequence of Result
        One per method (any backend).
    seconds_by_label : mapping of str to sequence of float
        Repeat durations [s] per `Result.label`; a result without an entry uses its
        ``timings['solve']`` (or ``'total'``) as a single sample.
    """
    rows = []
    for result in results:
        seconds = seconds_by_label.get(result.label)
        if seconds is None or len(seconds) == 0:
            timings = result.timings
            seconds = [timings.get("solve", timings.get("total", float("nan")))]
        rows.append(
            SolveRow(
                label=result.label,
                timing=TimingStats.of(seconds),
                factor_nnz=result.factor_nnz,
                cost=float(result.cost),
                rmse_poses=rmse(result.trajectory, dataset.gt_traj),
                rmse_landmarks=rmse(result.landmarks, dataset.gt_landmarks),
            )
        )
    return rows


_HEADER = (
    "method",
    "median [s]",
    "min [s]",
    "max [s]",
    "nnz(factor)",
    "cost",
    "RMSE poses [m]",
    "RMSE landmarks [m]",
)


def format_rows(rows: Sequence[SolveRow]) -> str:
    """The rows as an aligned plain-text table (header, rule, one line per row)."""
    cells = [_HEADER] + [
        (
            row.label,
            f"{row.timing.median:.4g}",
            f"{row.timing.minimum:.4g}",
            f"{row.timing.maximum:.4g}",
            "-" if row.factor_nnz is None else str(row.factor_nnz),
            f"{row.cost:.10g}",
            f"{row.rmse_poses:.6f}",
            f"{row.rmse_landmarks:.6f}",
        )
        for row in rows
    ]
    widths = [max(len(line[i]) for line in cells) for i in range(len(_HEADER))]
    lines = [
        "  ".join(
            text.ljust(width) if i == 0 else text.rjust(width)
            for i, (text, width) in enumerate(zip(line, widths, strict=True))
        )
        for line in cells
    ]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines)


def solve_table(
    dataset: Dataset, results: Sequence[Result], seconds_by_label: Mapping[str, Sequence[float]]
) -> str:
    """`solve_rows` formatted by `format_rows`, under one line describing the dataset."""
    rows = solve_rows(dataset, results, seconds_by_label)
    repeats = sorted({row.timing.repeats for row in rows})
    repeat_text = "/".join(str(r) for r in repeats)
    title = f"{dataset.summary()}; solve time over {repeat_text} repeat(s)"
    return f"{title}\n{format_rows(rows)}"
