"""Figures of an iterative solve as PNG files: before/after optimisation against ground
truth, and the cost per iteration on a log scale.

Matplotlib's object API only (``matplotlib.figure.Figure``): nothing opens a window. A
caller that wants one passes its own ``figure`` (e.g. from ``pyplot.figure()``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..schema.dataset import Dataset, Result


def _draw_estimate(
    ax: Axes, dataset: Dataset, trajectory: np.ndarray, landmarks: np.ndarray, title: str
) -> None:
    ax.plot(*dataset.gt_traj.T, color="0.35", lw=1.0, label="ground truth trajectory")
    ax.scatter(
        dataset.gt_landmarks[:, 0],
        dataset.gt_landmarks[:, 1],
        s=40,
        marker="o",
        facecolors="none",
        edgecolors="0.35",
        label="ground truth landmarks",
    )
    ax.plot(*trajectory.T, color="C3", lw=0.9, label="estimate trajectory")
    ax.scatter(
        landmarks[:, 0], landmarks[:, 1], s=16, marker="x", color="C3", label="estimate landmarks"
    )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.grid(True, lw=0.3)


def before_after_figure(
    dataset: Dataset, initial: np.ndarray, result: Result, figure: Figure | None = None
) -> Figure:
    """Two panels: the initial estimate and the optimised one, each over the ground truth.

    Parameters
    ----------
    dataset : Dataset
        Supplies the ground truth and the state layout.
    initial : ndarray, shape (n_cols,)
        State the optimisation started from [m].
    result : Result
        The optimised estimate.
    figure : Figure, optional
        Figure to draw into; a new one if omitted.
    """
    fig = Figure(figsize=(13, 6)) if figure is None else figure
    before_traj, before_lms = dataset.layout.split(initial)
    ax_before, ax_after = fig.subplots(1, 2)
    _draw_estimate(ax_before, dataset, before_traj, before_lms, "before optimisation")
    _draw_estimate(
        ax_after,
        dataset,
        result.trajectory,
        result.landmarks,
        f"after: {result.label}, {result.iterations} iteration(s)",
    )
    ax_after.legend(loc="best", fontsize="small")
    fig.suptitle(f"{dataset.name}: estimate vs ground truth")
    return fig


def plot_before_after(
    dataset: Dataset, initial: np.ndarray, result: Result, path: str | Path
) -> Path:
    """Write `before_after_figure` to ``path`` (PNG) and return the path."""
    return _save(before_after_figure(dataset, initial, result), path)


def cost_history(result: Result) -> np.ndarray:
    """Cost at the start of every iteration, then the final cost; shape (len(trace) + 1,).

    Rejected (LM) tries repeat the cost they started from.
    """
    if not result.trace:
        return np.array([result.cost])
    return np.array([r.cost_before for r in result.trace] + [result.cost])


def cost_figure(results: Sequence[Result], figure: Figure | None = None) -> Figure:
    """Cost per iteration (log scale), and its excess over the lowest cost reached.

    Parameters
    ----------
    results : sequence of Result
        Iterative results (their `Result.trace`); one line each, labelled by `Result.label`.
    figure : Figure, optional
        Figure to draw into; a new one if omitted.
    """
    fig = Figure(figsize=(12, 5)) if figure is None else figure
    ax_cost, ax_excess = fig.subplots(1, 2)
    floor = min(float(cost_history(r).min()) for r in results) if results else 0.0
    for k, result in enumerate(results):
        history = cost_history(result)
        iterations = np.arange(len(history))
        ax_cost.plot(iterations, history, "o-", color=f"C{k}", ms=3, label=result.label)
        rejected = [i for i, r in enumerate(result.trace) if not r.accepted]
        if rejected:
            ax_cost.plot(
                np.array(rejected) + 1, history[np.array(rejected) + 1], "x", color=f"C{k}", ms=8
            )
        excess = history - floor
        shown = excess > 0
        ax_excess.plot(iterations[shown], excess[shown], "o-", color=f"C{k}", ms=3)
    ax_cost.set_yscale("log")
    ax_cost.set_xlabel("iteration")
    ax_cost.set_ylabel("cost  Σ‖whitened residual‖²")
    ax_cost.set_title("cost per iteration (x: rejected step)")
    ax_cost.grid(True, which="both", lw=0.3)
    if results:
        ax_cost.legend(loc="best", fontsize="small")
    ax_excess.set_yscale("log")
    ax_excess.set_xlabel("iteration")
    ax_excess.set_ylabel("cost − lowest cost reached")
    ax_excess.set_title(f"excess cost (lowest: {floor:.10g})")
    ax_excess.grid(True, which="both", lw=0.3)
    return fig


def plot_cost(results: Sequence[Result], path: str | Path) -> Path:
    """Write `cost_figure` to ``path`` (PNG) and return the path."""
    return _save(cost_figure(results), path)


def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path
