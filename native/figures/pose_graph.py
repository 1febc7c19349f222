"""Figure of pose-graph estimates: trajectories with heading arrows, landmarks, loop closures.

matplotlib's object API only (``matplotlib.figure.Figure``), as in `native.figures.plots`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..schema.pose_graph import PoseGraph, PoseGraphEstimate

MAX_ARROWS = 150
"""Heading arrows drawn per estimate (every k-th pose), so long trajectories stay legible."""


def pose_graph_figure(
    graph: PoseGraph,
    estimates: Sequence[PoseGraphEstimate],
    start: np.ndarray | None = None,
    figure: Figure | None = None,
) -> Figure:
    """Each estimate's trajectory with heading arrows and landmarks; loop closures (factors
    between non-consecutive poses) of the first estimate as faint lines; ``start`` (n, 3)
    dashed."""
    fig = Figure(figsize=(8, 7)) if figure is None else figure
    ax = fig.add_subplot()
    if start is not None:
        ax.plot(*np.asarray(start)[:, :2].T, color="0.6", lw=0.8, ls="--", label="start")
    rp = graph.relative_pose
    loops = np.flatnonzero(np.abs(rp.j - rp.i) > 1)
    if estimates and loops.size:
        p = estimates[0].poses
        segments = np.stack([p[rp.i[loops], :2], p[rp.j[loops], :2]], axis=1)
        for a, b in segments[:2000]:
            ax.plot([a[0], b[0]], [a[1], b[1]], color="tab:orange", lw=0.3, alpha=0.4)
    scale = 0.0
    for n, est in enumerate(estimates):
        color = f"C{n}"
        p = est.poses
        ax.plot(*p[:, :2].T, color=color, lw=1.0, label=f"{est.label} (chi2 {est.cost:.6g})")
        extent = float(np.ptp(p[:, :2], axis=0).max()) if len(p) > 1 else 1.0
        scale = scale or 0.03 * max(extent, 1e-9)
        step = max(1, len(p) // MAX_ARROWS)
        q = p[::step]
        ax.quiver(
            q[:, 0],
            q[:, 1],
            scale * np.cos(q[:, 2]),
            scale * np.sin(q[:, 2]),
            color=color,
            angles="xy",
            scale_units="xy",
            scale=1.0,
            width=0.002,
        )
        if len(est.landmarks):
            ax.scatter(est.landmarks[:, 0], est.landmarks[:, 1], s=18, marker="x", color=color)
    ax.set_aspect("equal")
    ax.set_title(graph.summary(), fontsize=8)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7, loc="best")
    return fig


def write_pose_graph_figure(
    path: str | Path,
    graph: PoseGraph,
    estimates: Sequence[PoseGraphEstimate],
    start: np.ndarray | None = None,
) -> Path:
    """`pose_graph_figure` saved as PNG; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pose_graph_figure(graph, estimates, start).savefig(path, dpi=130)
    return path
