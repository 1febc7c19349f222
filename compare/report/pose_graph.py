"""The report's section for a pose graph (`compare.checks.pose_graph.PoseGraphComparison`)::

    <name>_estimate.png      native and GTSAM estimates over the start (heading arrows)
    <name>_difference.png    per pose: position difference after aligning at pose 0, and
                             heading difference, native against GTSAM (log scale)
    <name>_ellipses.png      3σ position ellipses of the sampled marginals, both backends
    <name>_factors.png       sparsity of the triangular factor per ordering: native's
                             (CHOLMOD's L of AᵀA, LU's U with COLAMD) and GTSAM's R (COLAMD,
                             METIS, natural)
    <name>_cost.png          chi2 per Gauss-Newton iteration, native and GTSAM
    <name>_global.png        at a local minimum: native's estimate and the certified
                             optimum refined in chi2 (`compare.certify`)

Every figure is drawn from what the comparison holds, except the factors: they are computed
here at native's estimate (the comparison's runs keep no factor).
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse
from matplotlib.ticker import LogFormatter, NullFormatter

from native.figures.convergence import cost_figure
from native.figures.plots import factor_spy_figure
from native.figures.pose_graph import pose_graph_figure
from native.pose_graph import se2
from native.pose_graph.initialization import initial_values
from native.pose_graph.linearization import linearize, whiten
from native.schema.pose_graph import PoseGraphEstimate
from native.solvers.registry import available_methods, solve
from slam_gtsam.pose_graph import pose_graph_factor

from ..checks.pose_graph import PoseGraphComparison

LOG_FLOOR = 1e-17
"""Differences below this [m, rad] are drawn at it on log axes."""

ELLIPSE_SIGMA = 3.0
"""Ellipses are drawn at this many standard deviations."""

ELLIPSE_SIZE = 0.03
"""The largest ellipse is magnified to about this fraction of the map's extent."""

NATIVE_FACTORS = ("cholmod", "lu_colamd")
"""Native methods whose factor the sparsity figure shows (where installed)."""

GTSAM_ORDERINGS = ("colamd", "metis", "natural")
"""GTSAM orderings whose R the sparsity figure shows."""

NATURAL_MAX_COLS = 3000
"""The natural (file) ordering's R is drawn only up to this many columns: on a large graph
with loop closures it fills in towards dense (w10000: 30,000 columns, ~1e8 entries)."""


def _aligned(poses: np.ndarray) -> np.ndarray:
    return se2.between(np.broadcast_to(poses[0], poses.shape), poses)


def difference_figure(c: PoseGraphComparison) -> Figure:
    """Per pose, |position difference| after aligning both at pose 0 and |heading
    difference|, of every native run against GTSAM's (log scale)."""
    fig = Figure(figsize=(12, 4.5), layout="constrained")
    ax_xy, ax_theta = fig.subplots(1, 2, sharex=True)
    ref = _aligned(c.reference.poses)
    for k, run in enumerate(r for r in c.runs if np.all(np.isfinite(r.poses))):
        ours = _aligned(run.poses)
        position = np.linalg.norm(ours[:, :2] - ref[:, :2], axis=1)
        heading = np.abs(se2.wrap_angle(run.poses[:, 2] - c.reference.poses[:, 2]))
        style = {"color": f"C{k}", "lw": 0.8, "label": run.label}
        ax_xy.plot(np.maximum(position, LOG_FLOOR), **style)
        ax_theta.plot(np.maximum(heading, LOG_FLOOR), **style)
    for ax, what in ((ax_xy, "position difference [m]"), (ax_theta, "heading difference [rad]")):
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(LogFormatter(labelOnlyBase=True))
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("pose index")
        ax.set_ylabel(what)
        ax.grid(True, lw=0.3)
    ax_xy.legend(loc="best", fontsize="small")
    fig.suptitle(f"{c.graph.name}: native against {c.reference.label} (aligned at pose 0)")
    return fig


def ellipse_figure(c: PoseGraphComparison) -> Figure | None:
    """3σ position ellipses of the sampled marginals, native (solid) and GTSAM (dashed), at
    native's estimate; None when no marginals were compared."""
    b = c.marginal_blocks
    run = next((r for r in c.runs if np.all(np.isfinite(r.poses))), None)
    if not b or run is None:
        return None
    pi, li = b["pose_ids"], b["landmark_ids"]
    centres = np.vstack([run.poses[pi, :2], run.landmarks[li]])
    covs = {}
    for side in ("native", "gtsam"):
        rot = se2.rotation(run.poses[pi, 2])  # pose covariances are in the pose's frame
        pose_xy = rot @ b[f"{side}_poses"][:, :2, :2] @ np.swapaxes(rot, -1, -2)
        covs[side] = np.concatenate([pose_xy, b[f"{side}_landmarks"]])
    fig = Figure(figsize=(8, 7))
    ax = fig.add_subplot()
    ax.plot(*run.poses[:, :2].T, color="0.6", lw=0.8, label=f"{run.label} trajectory")
    extent = float(np.ptp(run.poses[:, :2], axis=0).max()) if len(run.poses) > 1 else 1.0
    largest = ELLIPSE_SIGMA * float(np.sqrt(max(np.linalg.eigvalsh(covs["gtsam"]).max(), 1e-300)))
    magnify = max(1.0, float(10 ** np.floor(np.log10(ELLIPSE_SIZE * extent / largest))))
    for side, style in (("native", {"ec": "C0", "ls": "-"}), ("gtsam", {"ec": "C3", "ls": "--"})):
        for centre, cov in zip(centres, covs[side], strict=True):
            w, v = np.linalg.eigh(cov)
            width, height = 2 * ELLIPSE_SIGMA * magnify * np.sqrt(np.maximum(w, 0.0))
            angle = float(np.degrees(np.arctan2(v[1, 1], v[0, 1])))
            ax.add_patch(Ellipse(centre, height, width, angle=angle, fill=False, lw=1, **style))
        ax.plot([], [], color=style["ec"], ls=style["ls"], label=side)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(
        f"{c.graph.name}: {ELLIPSE_SIGMA:g}σ marginal position covariance of {len(pi)} poses"
        f" and {len(li)} landmarks, magnified ×{magnify:g}",
        fontsize=10,
    )
    ax.legend(loc="best", fontsize="small")
    ax.grid(True, lw=0.3)
    return fig


def factors_figure(c: PoseGraphComparison) -> Figure | None:
    """Spy plots of native's factors (top row) and GTSAM's R per ordering (bottom row), at
    native's estimate (GTSAM's natural ordering up to `NATURAL_MAX_COLS` columns); None
    when native has no finite estimate."""
    run = next((r for r in c.runs if np.all(np.isfinite(r.poses))), None)
    if run is None:
        return None
    graph = c.graph
    start = initial_values(graph)
    A, b = linearize(whiten(graph, start[0]), run.poses, run.landmarks)
    panels: list[list[tuple[str, Any]]] = [[], []]
    for method in (m for m in NATIVE_FACTORS if m in available_methods()):
        solution = solve(A, b, method)
        if solution.factor is not None:
            panels[0].append((f"native: {method} ({solution.factor_name})", solution.factor))
    for ordering in GTSAM_ORDERINGS:
        if ordering == "natural" and graph.layout.n_cols > NATURAL_MAX_COLS:
            continue
        factor = pose_graph_factor(graph, run.poses, run.landmarks, ordering)
        panels[1].append((f"gtsam: {ordering} (R)", factor))
    rows = [row for row in panels if row]
    cols = max(len(r) for r in rows)
    fig = Figure(figsize=(3.6 * cols, 4.2 * len(rows)), layout="constrained")
    subfigs = np.asarray(fig.subfigures(len(rows), cols, squeeze=False))
    for i, row in enumerate(rows):
        for j, (title, factor) in enumerate(row):
            factor_spy_figure(factor, "\n".join(textwrap.wrap(title, 30)), figure=subfigs[i, j])
    return fig


def pose_graph_section(c: PoseGraphComparison, directory: Path) -> list[str]:
    """The Markdown of one pose graph, its figures saved into ``directory``."""
    name = c.graph.name
    lines = [f"## {name}", "", f"{c.graph.summary()}. Reference: `{c.reference.label}`.", ""]
    if c.fault is not None:
        lines += [f"**Fault injected into native: `{c.fault}`.**", ""]
    lines += [f"> {n}" for n in c.notes] + ([""] if c.notes else [])
    rows = [
        (
            f"`{x.run}`",
            x.name,
            f"{x.value:.2e}",
            f"{x.tolerance:.1e}",
            ("ok" if x.passed else "**DISAGREE**") + (f" ({x.detail})" if x.detail else ""),
        )
        for x in c.checks
    ]
    lines += md_table(("run", "check", "value", "tolerance", "verdict"), rows)
    lines += [f"**Diagnosis:** {c.diagnosis}", ""]
    if c.linearization is not None:
        lines += [f"- {k.summary()}" for k in c.linearization.kinds] + [""]
    phases = ", ".join(f"{k} {v:.2f} s" for k, v in c.timings.items())
    lines += [f"Time per phase: {phases}; total {c.seconds:.2f} s.", ""]
    start = initial_values(c.graph)[0]
    shown: list[PoseGraphEstimate] = [r for r in c.runs if np.all(np.isfinite(r.poses))]
    figures: list[tuple[str, Figure | None, str]] = [
        ("estimate", pose_graph_figure(c.graph, [*shown[:1], c.reference], start), "estimates"),
        ("difference", difference_figure(c), "per-pose difference"),
        ("ellipses", ellipse_figure(c), "covariance ellipses"),
        ("factors", factors_figure(c), "factor sparsity per ordering"),
        ("cost", cost_figure([*shown, c.reference]), "chi2 per iteration"),  # type: ignore[list-item]
    ]
    for key, fig, alt in figures:
        if fig is not None:
            fig.savefig(directory / f"{name}_{key}.png", dpi=100)
            lines += [f"![{name} {alt}]({name}_{key}.png)", ""]
    return lines + _certificate_lines(c, directory)


def _certificate_lines(c: PoseGraphComparison, directory: Path) -> list[str]:
    """The certificate behind the ``global`` row; for a local minimum, both trajectories."""
    report = c.certificate
    if report is None:
        return []
    from ..certify.figures import trajectories_figure
    from ..certify.report import verdict_line

    cert = report.final_certificate
    lines = [
        f"**Global optimality** (docs/certificate.md): λ_min(S) = {cert.lambda_min:.3g} against "
        f"−η = {-cert.eta:.3g} at rank {cert.rank}; {verdict_line(report)}.",
        "",
    ]
    if report.lower_found:
        name = c.graph.name
        trajectories_figure(report, directory / f"{name}_global.png")
        lines += [f"![{name}: the local minimum and the certified optimum]({name}_global.png)", ""]
    return lines


def pose_graph_summary(comparisons: Sequence[PoseGraphComparison]) -> list[str]:
    """The report's table of every pose graph: sizes, both chi2, the verdict."""
    rows = [
        (
            c.graph.name,
            c.graph.source_format or "-",
            str(c.graph.n_poses),
            str(c.graph.n_landmarks),
            str(c.graph.n_factors),
            f"{c.reference.cost:.10g}",
            ", ".join(f"{r.cost:.10g}" for r in c.runs),
            "agree" if c.passed else "**DISAGREE**",
        )
        for c in comparisons
    ]
    header = ("pose graph", "format", "poses", "landmarks", "factors", "GTSAM chi2")
    return ["## Pose graphs", "", *md_table((*header, "native chi2", "verdict"), rows)]


def md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """A Markdown table's lines, then an empty line."""
    out = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    out += ["| " + " | ".join(row) + " |" for row in rows]
    return [*out, ""]
