"""The report's figures (matplotlib's object API only: nothing opens a window).

Each function returns a `matplotlib.figure.Figure`; `compare.report.document` saves them
next to ``report.md``. Sizes are chosen for the size they are shown at (100 dpi), and
panel titles are wrapped so that neighbours never overlap.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.sparse
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse
from matplotlib.ticker import LogFormatter, NullFormatter

from native.figures.plots import factor_spy_figure
from native.schema.dataset import Dataset, MarginalBlocks, Result

from ..checks.matrix import MatrixResult
from ..pipeline import DatasetComparison

ELLIPSE_SIGMA = 3.0
"""Ellipses are drawn at this many standard deviations."""

ELLIPSE_SIZE = 0.03
"""The largest ellipse is magnified to this fraction of the map's extent (the course's
covariances are centimetres on a 10 m map: invisible unmagnified)."""

LOG_FLOOR = 1e-17
"""Differences below this [m] are drawn at it on log axes (exact zeros have no log)."""

FACTOR_COLUMNS = 4
"""Spy plots per row of the factors figure."""


def chi2_figure(comparisons: Sequence[DatasetComparison]) -> Figure:
    """Final cost / (M - N) per dataset against the 2σ band of a χ²(M - N) variable."""
    fig = Figure(figsize=(max(5.0, 1.3 * len(comparisons) + 2.0), 4.5))
    fig.subplots_adjust(bottom=0.25, top=0.9, left=0.14, right=0.97)
    ax = fig.add_subplot()
    for k, c in enumerate(comparisons):
        dof = c.dataset.n_rows - c.dataset.n_cols
        cost = c.matrix.result(c.matrix.reference).cost
        band = 2.0 * np.sqrt(2.0 / dof)
        ax.errorbar(k, 1.0, yerr=band, color="0.55", capsize=8, lw=1.5)
        ax.plot(k, cost / dof, "o", color=f"C{k}", ms=8)
    ax.axhline(1.0, color="0.4", lw=0.8, ls="--")
    ax.set_xlim(-0.6, len(comparisons) - 0.4)
    ax.set_xticks(range(len(comparisons)), [c.dataset.name for c in comparisons])
    for label in ax.get_xticklabels():
        label.set_rotation(20)
        label.set_horizontalalignment("right")
    ax.set_ylabel("final cost / (M − N)")
    ax.set_title("χ² consistency\n(grey: 1 ± 2σ of χ²(M − N) / (M − N))", fontsize=10)
    ax.grid(True, lw=0.3)
    return fig


def difference_figure(matrix: MatrixResult) -> Figure:
    """Per-variable distance of every result from the reference, raw and shape, log scale."""
    ref = matrix.result(matrix.reference)
    others = [r for r in matrix.results if r is not ref]
    fig = Figure(figsize=(13, 7), layout="constrained")
    axes = fig.subplots(2, 2, sharex="col")
    for k, r in enumerate(others):
        style = {"color": f"C{k % 10}", "lw": 0.8, "label": r.label}
        if r.backend == "gtsam":
            style["ls"] = "--"
        for col, (a, b) in enumerate(
            ((r.trajectory, ref.trajectory), (r.landmarks, ref.landmarks))
        ):
            raw = np.linalg.norm(a - b, axis=1)
            shape = np.linalg.norm((a - r.trajectory[0]) - (b - ref.trajectory[0]), axis=1)
            marker = "" if col == 0 else "."
            axes[0, col].plot(np.maximum(raw, LOG_FLOOR), marker=marker, **style)
            axes[1, col].plot(np.maximum(shape, LOG_FLOOR), marker=marker, **style)
    for row, what in enumerate(("raw |a − b|", "shape |(a − a_r0) − (b − b_r0)|")):
        for col, kind in enumerate(("pose", "landmark")):
            ax = axes[row, col]
            ax.set_yscale("log")
            # Plain-text labels (1e-09): mathtext ones made text layout the slowest step.
            ax.yaxis.set_major_formatter(LogFormatter(labelOnlyBase=True))
            ax.yaxis.set_minor_formatter(NullFormatter())
            ax.set_ylabel(f"{what} [m]")
            ax.grid(True, lw=0.3)
            if row == 1:
                ax.set_xlabel(f"{kind} index")
    axes[0, 0].set_title("poses")
    axes[0, 1].set_title("landmarks")
    if others:  # outside the axes: inside, it hid the very lines it names
        fig.legend(
            *axes[0, 0].get_legend_handles_labels(), loc="outside right upper", fontsize="x-small"
        )
    fig.suptitle(f"{matrix.dataset}: difference from {matrix.reference}")
    return fig


def ellipse_figure(
    dataset: Dataset,
    native_blocks: MarginalBlocks,
    gtsam_blocks: MarginalBlocks,
    native_result: Result,
    reference: Result,
) -> Figure:
    """3σ ellipses of each variable's covariance relative to pose 0, from both backends.

    The prior only sees pose 0 and everything else only differences, so pose 0's offset
    and the map's shape are independent: every marginal is ``Σ_ii = Σ_00 + C_i`` with
    ``C_i = Cov(x_i - r_0)``. The raw marginals are therefore all ~``Σ_00`` (1 m² for the
    unit prior) and look alike; ``C_i = Σ_ii - Σ_00`` shows what the measurements determine.
    Both block sets must include pose 0.
    """
    fig = Figure(figsize=(8, 7))
    ax = fig.add_subplot()
    ax.plot(*reference.trajectory.T, color="0.6", lw=0.8, label=f"{reference.label} trajectory")
    centres_native = np.vstack(
        [
            native_result.trajectory[native_blocks.pose_ids],
            native_result.landmarks[native_blocks.landmark_ids],
        ]
    )
    centres_gtsam = np.vstack(
        [
            reference.trajectory[gtsam_blocks.pose_ids],
            reference.landmarks[gtsam_blocks.landmark_ids],
        ]
    )
    covs = []
    for blocks in (native_blocks, gtsam_blocks):
        first = np.flatnonzero(np.asarray(blocks.pose_ids) == 0)
        assert first.size, "the marginal blocks must include pose 0"
        gauge = blocks.poses[first[0]]
        covs.append(np.concatenate([blocks.poses, blocks.landmarks]) - gauge)
    covs_native, covs_gtsam = covs
    extent = float(np.ptp(np.vstack([reference.trajectory, reference.landmarks]), axis=0).max())
    largest = ELLIPSE_SIGMA * float(np.sqrt(np.max(np.linalg.eigvalsh(covs_gtsam))))
    magnify = max(1.0, float(10 ** np.floor(np.log10(ELLIPSE_SIZE * extent / largest))))
    for centres, covs, style in (
        (centres_native, covs_native, {"ec": "C0", "ls": "-", "lw": 1.2}),
        (centres_gtsam, covs_gtsam, {"ec": "C3", "ls": "--", "lw": 1.0}),
    ):
        for centre, cov in zip(centres, covs, strict=True):
            w, v = np.linalg.eigh(cov)
            width, height = 2 * ELLIPSE_SIGMA * magnify * np.sqrt(np.maximum(w, 0.0))
            angle = float(np.degrees(np.arctan2(v[1, 1], v[0, 1])))
            ax.add_patch(Ellipse(centre, height, width, angle=angle, fill=False, **style))
    ax.plot([], [], color="C0", lw=1.2, label=f"{native_result.label}")
    ax.plot([], [], color="C3", ls="--", lw=1.0, label=f"{reference.label}")
    ax.scatter(
        reference.landmarks[:, 0], reference.landmarks[:, 1], s=8, color="0.3", label="landmarks"
    )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(
        f"{dataset.name}: {ELLIPSE_SIGMA:g}σ covariance relative to pose 0, magnified ×{magnify:g}"
    )
    ax.legend(loc="best", fontsize="small")
    ax.grid(True, lw=0.3)
    return fig


def factors_figure(results: Sequence[Result]) -> Figure | None:
    """Spy plots of the triangular factors: native's on the first row(s), GTSAM's below.

    The teaching comparison is the side by side: native's ``U`` (LU), ``R`` (QR) and ``L``
    (CHOLMOD) for each of its orderings, and GTSAM's ``R`` from its Bayes tree for each of
    its orderings (one per ordering: the linear solvers of one ordering share the pattern's
    size). A factor with the same pattern as one already drawn (``lu_colamd_manual``
    reuses ``lu_colamd``'s) is named in that one's title instead of drawn again. Titles are
    wrapped so that neighbouring panels never overlap. None if no result has a factor.
    """
    rows: list[list[tuple[Result, list[str]]]] = []
    for backend in ("native", "gtsam"):
        drawn: list[tuple[Result, list[str]]] = []
        orderings: set[str | None] = set()
        for r in results:
            if r.backend != backend or r.factor is None:
                continue
            if backend == "gtsam":
                if r.run.ordering in orderings:
                    continue
                orderings.add(r.run.ordering)
            twin = next((d for d in drawn if _same_pattern(d[0].factor, r.factor)), None)
            if twin is None:
                drawn.append((r, []))
            else:
                twin[1].append(r.method)
        if drawn:
            rows.append(drawn)
    if not rows:
        return None
    cols = min(FACTOR_COLUMNS, max(len(r) for r in rows))
    grid = [row[k : k + cols] for row in rows for k in range(0, len(row), cols)]
    fig = Figure(figsize=(3.6 * cols, 4.2 * len(grid)), layout="constrained")
    subfigs = np.asarray(fig.subfigures(len(grid), cols, squeeze=False))
    for i, line in enumerate(grid):
        for j in range(cols):
            sub = subfigs[i, j]
            if j >= len(line):
                continue
            result, twins = line[j]
            title = f"{result.backend}: {result.method.replace('/', ' / ')}"
            title += f" (= {', '.join(twins)})" if twins else ""
            factor_spy_figure(result.factor, "\n".join(textwrap.wrap(title, 30)), figure=sub)
    return fig


def _same_pattern(a: Any, b: Any) -> bool:
    """Whether two sparse matrices have the same shape and non-zero pattern."""
    if a.shape != b.shape or a.nnz != b.nnz:
        return False
    a, b = scipy.sparse.csr_array(a, copy=True), scipy.sparse.csr_array(b, copy=True)
    a.sort_indices()  # on copies: the results' factors are never touched
    b.sort_indices()
    return bool(np.array_equal(a.indptr, b.indptr) and np.array_equal(a.indices, b.indices))


def agreement_figure(matrix: MatrixResult) -> Figure:
    """The cell matrix: worst shape difference of every native × GTSAM pair (log10)."""
    natives = [r.label for r in matrix.results if r.backend == "native"]
    gtsams = [r.label for r in matrix.results if r.backend == "gtsam"]
    values = np.full((len(natives), len(gtsams)), np.nan)
    failed = np.zeros_like(values, dtype=bool)
    for cell in matrix.cells:
        i, j = natives.index(cell.a_label), gtsams.index(cell.b_label)
        values[i, j] = max(cell.pose_shape.max_abs, cell.landmark_shape.max_abs, LOG_FLOOR)
        failed[i, j] = not cell.passed
    fig = Figure(figsize=(max(6.0, 0.35 * len(gtsams) + 4.0), 0.45 * len(natives) + 2.5))
    ax = fig.add_subplot()
    image = ax.imshow(np.log10(values), aspect="auto", cmap="viridis")
    fig.colorbar(image, ax=ax, label="log10 worst shape difference [m]")
    for i, j in zip(*np.nonzero(failed), strict=True):
        ax.text(j, i, "x", ha="center", va="center", color="red", fontsize=9)
    ax.set_yticks(range(len(natives)), [n.removeprefix("native:") for n in natives])
    ax.set_xticks(
        range(len(gtsams)), [g.removeprefix("gtsam:") for g in gtsams], rotation=90, fontsize=7
    )
    ax.set_title(f"{matrix.dataset}: native × GTSAM (x: disagrees)")
    return fig
