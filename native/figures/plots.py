"""Figures as PNG files: the estimate against ground truth, and the sparsity of a factor.

Uses matplotlib's object API (``matplotlib.figure.Figure``), never pyplot's global state, so
nothing opens a window. A caller that wants a window passes its own ``figure``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import scipy.sparse
from matplotlib.figure import Figure

from ..schema.dataset import Dataset, Result


def estimate_figure(
    dataset: Dataset, results: Sequence[Result], figure: Figure | None = None
) -> Figure:
    """Trajectory and landmarks of each result over the ground truth.

    Parameters
    ----------
    dataset : Dataset
        Supplies the ground truth.
    results : sequence of Result
        One or several estimates; each gets its own colour, labelled by `Result.label`.
    figure : Figure, optional
        Figure to draw into (e.g. from ``pyplot.figure()`` to show it); a new one if omitted.
    """
    fig = Figure(figsize=(8, 7)) if figure is None else figure
    ax = fig.add_subplot()
    ax.plot(*dataset.gt_traj.T, color="0.3", lw=1.0, label="ground truth trajectory")
    ax.scatter(
        dataset.gt_landmarks[:, 0],
        dataset.gt_landmarks[:, 1],
        s=40,
        marker="o",
        facecolors="none",
        edgecolors="0.3",
        label="ground truth landmarks",
    )
    several = len(results) > 1
    for k, result in enumerate(results):
        color = f"C{k}"
        line_label = f"{result.label} (x: landmarks)" if several else f"{result.label} trajectory"
        marker_label = "_hidden" if several else f"{result.label} landmarks"
        ax.plot(*result.trajectory.T, color=color, lw=0.8, label=line_label)
        ax.scatter(
            result.landmarks[:, 0],
            result.landmarks[:, 1],
            s=14,
            marker="x",
            color=color,
            label=marker_label,
        )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{dataset.name}: estimate vs ground truth")
    ax.legend(loc="best", fontsize="small")
    ax.grid(True, lw=0.3)
    return fig


def plot_estimate(dataset: Dataset, results: Sequence[Result], path: str | Path) -> Path:
    """Write `estimate_figure` to ``path`` (PNG) and return the path."""
    return _save(estimate_figure(dataset, results), path)


def factor_spy_figure(factor: Any, title: str, figure: Figure | None = None) -> Figure:
    """Sparsity pattern of a triangular factor (``U`` or ``R``), with its nnz in the title.

    Parameters
    ----------
    factor : scipy sparse array, shape (N, N)
    title : str
        Usually the method and factor name (``lu_colamd: U``).
    figure : Figure, optional
        Figure to draw into; a new one if omitted.
    """
    fig = Figure(figsize=(6, 6)) if figure is None else figure
    ax = fig.add_subplot()
    coo = scipy.sparse.coo_array(factor)
    stored = coo.data != 0
    n_rows, n_cols = coo.shape
    # One pixel-sized marker per non-zero: never allocates an N x N array.
    ax.plot(coo.col[stored], coo.row[stored], ",", color="black", rasterized=True)
    ax.set_xlim(-0.5, n_cols - 0.5)
    ax.set_ylim(n_rows - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_title(f"{title}\n{n_rows} x {n_cols}, nnz = {int(stored.sum()):,}", fontsize=9)
    return fig


def plot_factor_spy(factor: Any, path: str | Path, title: str) -> Path:
    """Write `factor_spy_figure` to ``path`` (PNG) and return the path."""
    return _save(factor_spy_figure(factor, title), path)


def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path
