"""The comparison of a dataset, and the report directory a student can paste from.

`write_report` turns any number of `compare.pipeline.DatasetComparison` (from
`compare.pipeline.compare_dataset`) into ``report.md`` and its PNGs::

    report.md                       everything below, figures linked relative to it
    chi2.png                        final cost / (M - N) per dataset, with the χ² band
    <name>_estimate.png             ground truth, native and GTSAM trajectory + landmarks
    <name>_difference.png           per-pose and per-landmark |native - GTSAM|, log scale
    <name>_ellipses.png             3σ marginal covariance ellipses from both backends
    <name>_factors.png              spy plots of native's factors (U, R, L) and GTSAM's R
    <name>_cost.png                 bearing-range: cost per iteration, native and GTSAM
    <name>_agreement.png            with several GTSAM configurations: the cell matrix

and, for a pose graph, the figures of `compare.report.pose_graph` (its estimates over the
start, per-pose difference, ellipses, factor sparsity per ordering, chi2 per iteration).

χ² consistency: with correct covariances the final cost of a least-squares problem with M
residuals and N unknowns is χ²-distributed with M - N degrees of freedom::

    E[cost] = M - N,    sd[cost] = sqrt(2 (M - N)),    z = (cost - (M - N)) / sd

The conditioning section measures the course's QR-versus-LU lesson: cond(A) from the
extreme eigenvalues of AᵀA (Lanczos, shift-invert at 0 for the smallest), and for every
native solver the distance of its pose 0 from the prior's origin. Every factor but the
prior sees position differences only, so the exact optimum puts pose 0 on the prior's mean
(0, 0): ``|r0|`` is each solver's error in the gauge, the direction of AᵀA's smallest
eigenvalue, while its shape error is judged against GTSAM.

Reference: CMU 16-833 "Linear and Nonlinear SLAM Solvers" (timing tables "<method> takes
<t>s on average", the QR-versus-LU discussion).
"""

from __future__ import annotations

import datetime
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

import slam_gtsam
from native.course.linearization import linearize
from native.figures.convergence import cost_figure
from native.figures.plots import estimate_figure
from native.figures.summary import solve_rows
from native.schema.dataset import Result
from native.solvers.conditioning import condition_number
from native.solvers.marginals import native_marginals
from native.solvers.registry import SOLVERS

from ..checks.matrix import spaced_ids, start_point
from ..checks.pose_graph import PoseGraphComparison
from ..checks.summary import SUMMARY_COLUMNS
from ..pipeline import DatasetComparison
from ..tolerances import Tolerances
from .figures import (
    agreement_figure,
    chi2_figure,
    difference_figure,
    ellipse_figure,
    factors_figure,
)
from .pose_graph import md_table, pose_graph_section, pose_graph_summary

Progress = Callable[[str], None]
"""Receives one line of progress (the CLI prints it on stderr)."""

QR_METHODS: frozenset[str] = frozenset(n for n, s in SOLVERS.items() if s.factorizes == "A")
"""Native methods that factor A itself (the registry's ``factorizes == "A"``); every other
one works on AᵀA."""

ELLIPSE_POSES = 25
"""Poses with an ellipse (evenly spaced); each costs two solves per backend."""

ELLIPSE_LANDMARKS = 40
"""Landmarks with an ellipse (evenly spaced)."""


# --------------------------------------------------------------------------------------
# Measurements behind the report
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Conditioning:
    """The QR-versus-normal-equations lesson, measured on one dataset."""

    cond_A: float
    """2-norm condition number of the whitened A at the solution (NaN if not measured)."""
    gauge: dict[str, float] = field(default_factory=dict)
    """``|r0|`` [m] of every result by label: its distance from the exact gauge."""
    shape: dict[str, float] = field(default_factory=dict)
    """Worst shape difference [m] of every result against the reference, by label."""

    @property
    def cond_AtA(self) -> float:
        """``cond(A)²``, the condition number the normal equations work with."""
        return self.cond_A**2

    def family(self, results: Sequence[Result], qr: bool) -> list[str]:
        """Labels of the native results of the QR family (``qr=True``) or the AᵀA family."""
        return [
            r.label for r in results if r.backend == "native" and (r.run.solver in QR_METHODS) == qr
        ]


def conditioning(comparison: DatasetComparison) -> Conditioning:
    """Measure `Conditioning` for one comparison (unmodified A at the reference solution)."""
    matrix, dataset = comparison.matrix, comparison.dataset
    ref = matrix.result(matrix.reference)
    x = start_point(dataset) if dataset.model == "linear" else ref.state
    cond = float("nan")
    if np.all(np.isfinite(x)):
        A, _ = linearize(dataset, x, prior=comparison.prior)
        cond = condition_number(A)
    gauge = {r.label: float(np.hypot(*r.trajectory[0])) for r in matrix.results}
    shape = {
        a.a_label: max(a.pose_shape.max_abs, a.landmark_shape.max_abs)
        for a in matrix.versus_reference
    }
    return Conditioning(cond, gauge, shape)


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=100)
    return path


def _embed(fig: Figure, directory: Path, file: str, alt: str, caption: str = "") -> list[str]:
    """Save ``fig`` as ``directory/file`` and return its Markdown: the image, then the
    caption paragraph if any."""
    _save(fig, directory / file)
    return [f"![{alt}]({file})", "", *([caption, ""] if caption else [])]


# --------------------------------------------------------------------------------------
# report.md
# --------------------------------------------------------------------------------------


def write_report(
    comparisons: Sequence[DatasetComparison | PoseGraphComparison],
    directory: str | Path,
    *,
    tol: Tolerances | None = None,
    command: str | None = None,
    progress: Progress | None = None,
) -> Path:
    """Write ``report.md`` and its PNGs for ``comparisons`` into ``directory``.

    Parameters
    ----------
    comparisons : sequence of DatasetComparison or PoseGraphComparison
        One per dataset (`compare_dataset`) or pose graph
        (`compare.checks.pose_graph.compare_pose_graph`), in any mix: datasets first, then
        pose graphs (`compare.report.pose_graph`).
    directory : str or Path
        Created if missing; existing files of the same names are overwritten.
    tol : Tolerances, optional
        The tolerances used (shown in the report).
    command : str, optional
        The command line that produced the comparisons (shown in the report).
    progress : callable, optional
        Receives a line per figure written.

    Returns
    -------
    Path
        ``directory / 'report.md'``.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tol = Tolerances() if tol is None else tol
    say = progress or (lambda _message: None)
    stamp = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    lines = [
        "# slam-xcheck report: native against GTSAM",
        "",
        f"Generated {stamp}" + (f" by `{command}`" if command else "") + ".",
        "",
        "Every verdict comes from the rule derived from each problem and the arithmetic "
        "(decrement λ and separation s in standard deviations of the estimate, tolerances "
        "from floating-point error bounds, each row saying what its tolerance was derived "
        "from: docs/agreement.md).",
        "",
    ]
    datasets = [c for c in comparisons if isinstance(c, DatasetComparison)]
    graphs = [c for c in comparisons if isinstance(c, PoseGraphComparison)]
    if datasets:
        lines += _summary_section(datasets, directory)
    if graphs:
        lines += pose_graph_summary(graphs)
    conditions = {}
    for c in datasets:
        say(f"report: {c.dataset.name}")
        conditions[c.dataset.name] = conditioning(c)
        lines += _dataset_section(c, directory)
    if datasets:
        lines += _conditioning_section(datasets, conditions)
    for g in graphs:
        say(f"report: {g.graph.name}")
        lines += pose_graph_section(g, directory)
    path = directory / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _summary_section(comparisons: Sequence[DatasetComparison], directory: Path) -> list[str]:
    rows = []
    for c in comparisons:
        d, m = c.dataset, c.matrix
        dof = d.n_rows - d.n_cols
        cost = m.result(m.reference).cost
        z = (cost - dof) / np.sqrt(2.0 * dof)
        rows.append(
            (
                d.name,
                d.model,
                str(d.n_poses),
                str(d.n_landmarks),
                str(d.n_observations),
                str(d.n_rows),
                str(d.n_cols),
                str(dof),
                f"{cost:.6g}",
                f"{cost / dof:.4f}",
                f"{z:+.2f}",
                "agree" if m.passed else "**DISAGREE**",
            )
        )
    _save(chi2_figure(comparisons), directory / "chi2.png")
    header = (
        "dataset",
        "model",
        "poses",
        "landmarks",
        "observations",
        "M",
        "N",
        "M − N",
        "final cost",
        "cost / (M − N)",
        "z",
        "verdict",
    )
    return [
        "## Datasets and χ² consistency",
        "",
        *md_table(header, rows),
        "With correct covariances the final cost Σ‖whitened residual‖² is χ²-distributed with "
        "M − N degrees of freedom: mean M − N, standard deviation √(2(M − N)). `z` is the "
        "final cost's distance from that mean in standard deviations; |z| ≲ 2 says the noise "
        "model fits the data, a large positive z that the covariances are too small (or the "
        "model wrong), a large negative one that they are too large. The final cost is the "
        "reference's.",
        "",
        "![χ² consistency](chi2.png)",
        "",
    ]


def _dataset_section(c: DatasetComparison, directory: Path) -> list[str]:
    d, m = c.dataset, c.matrix
    name = d.name
    ref = m.result(m.reference)
    natives = [r for r in m.results if r.backend == "native"]
    finite = [r for r in natives if np.all(np.isfinite(r.state))]
    lines = [f"## {name}", "", f"{d.summary()}. Reference: `{m.reference}`.", ""]
    lines += [f"> {n}" for n in c.notes] + ([""] if c.notes else [])
    if c.fault is not None and c.fault.matrix is not None:
        lines += [
            f"**Fault injected into native: `{c.fault.fault.name}`** ({c.fault.fault.title}): "
            f"{c.fault.fault.mistake}. Status: **{c.fault.status}**.",
            "",
        ]
    lines += _agreement_lines(c, directory)
    lines += _timing_lines(c)
    lines += _figure_lines(c, directory, finite, ref)
    return lines


def _agreement_lines(c: DatasetComparison, directory: Path) -> list[str]:
    """The agreement matrix table, the other checks, the diagnosis (and the cell figure)."""
    m, name = c.matrix, c.dataset.name
    lines: list[str] = []
    lines += ["### Agreement matrix", ""]
    rows = []
    for a in m.versus_reference:
        result = m.result(a.a_label)
        by_name = {x.name: x for x in a.criteria}
        verdict = "ok" if a.passed else "**FAIL**: " + ", ".join(x.name for x in a.failed)
        if a.passed and a.named:
            verdict += f" ({a.b_label} named: not at the exact optimum)"
        rows.append(
            (
                f"`{a.a_label}`",
                *(f"{by_name[n].value:.2e}" for n, _ in SUMMARY_COLUMNS),
                f"{np.hypot(*result.trajectory[0]):.1e}",
                verdict,
            )
        )
    header = ("result", *(title for _, title in SUMMARY_COLUMNS), "‖r0‖ [m]")
    lines += md_table((*header, "verdict"), rows)
    for check in (m.linearization, m.marginals):
        if check is not None:
            lines.append(f"- {check.pretty_str().splitlines()[0]}")
    if m.iterations:
        good = sum(x.passed for x in m.iterations)
        lines.append(
            f"- iterations: {good} of {len(m.iterations)} run pairs agree at every iteration"
        )
    lines += [f"- skipped {s}" for s in m.skipped]
    lines += ["", f"**Diagnosis:** {c.diagnosis.summary}", ""]
    lines += [
        f"  - {detail.strip()}" if detail.startswith(" ") else f"- {detail}"
        for detail in c.diagnosis.details
    ] + [""]
    if len([r for r in m.results if r.backend == "gtsam"]) > 1 and m.cells:
        lines += _embed(
            agreement_figure(m), directory, f"{name}_agreement.png", f"{name} agreement matrix"
        )

    return lines


def _timing_lines(c: DatasetComparison) -> list[str]:
    """The timing table of every result."""
    d, m = c.dataset, c.matrix
    lines: list[str] = []
    lines += ["### Timing", ""]
    solve = solve_rows(d, m.results, {r.label: [r.timings.get("total", np.nan)] for r in m.results})
    lines += md_table(
        ("method", "average seconds", "factor nnz", "cost", "RMSE poses [m]", "RMSE landmarks [m]"),
        [
            (
                f"`{row.label}`",
                f"{row.timing.median:.4f}",
                "-" if row.factor_nnz is None else str(row.factor_nnz),
                f"{row.cost:.10g}",
                f"{row.rmse_poses:.6f}",
                f"{row.rmse_landmarks:.6f}",
            )
            for row in solve
        ],
    )
    lines += [
        "One run each, the whole solve (native: build + solve; GTSAM: graph, ordering, "
        "elimination, back substitution or the optimizer loop). `slam-xcheck bench` repeats "
        "and splits the phases.",
        "",
    ]

    return lines


def _figure_lines(
    c: DatasetComparison, directory: Path, finite: Sequence[Result], ref: Result
) -> list[str]:
    """Estimates, differences, ellipses, factors and the cost per iteration."""
    d, m, name = c.dataset, c.matrix, c.dataset.name
    natives = [r for r in m.results if r.backend == "native"]
    lines: list[str] = []
    lines += ["### Figures", ""]
    shown = ([finite[0]] if finite else []) + [ref]
    lines += _embed(
        estimate_figure(d, shown), directory, f"{name}_estimate.png", f"{name} estimates"
    )
    lines += _embed(
        difference_figure(m), directory, f"{name}_difference.png", f"{name} per-pose difference"
    )
    ellipses = _ellipses(c, finite[0] if finite else None, ref)
    if ellipses is not None:
        lines += _embed(
            ellipses,
            directory,
            f"{name}_ellipses.png",
            f"{name} covariance ellipses",
            "Ellipses: marginal covariances from native's AᵀA (solid) and `gtsam.Marginals` "
            "(dashed), minus pose 0's. The prior sees pose 0 alone and every other factor "
            "differences only, so each marginal is pose 0's (the gauge: 1 m² for the unit "
            "prior) plus the covariance relative to pose 0 drawn here.",
        )
    spy = factors_figure([*natives, *_gtsam_factors(c)])
    if spy is not None:
        lines += _embed(
            spy,
            directory,
            f"{name}_factors.png",
            f"{name} factors",
            "Factors: native's triangular factors (U of LU, R of QR, L of CHOLMOD) on the top "
            "row(s), GTSAM's R from its elimination, one per ordering, below. Fill-in is the "
            "ordering's doing: compare the nnz in the titles.",
        )
    iterative = [r for r in m.results if r.trace and np.isfinite(r.cost)]
    if d.model == "bearing_range" and iterative:
        lines += _embed(
            cost_figure(iterative), directory, f"{name}_cost.png", f"{name} cost per iteration"
        )
    return lines


def _gtsam_factors(c: DatasetComparison) -> list[Result]:
    """GTSAM results with their R for every ordering: those of the matrix, plus a solve with
    the reference's optimizer and linear solver for each ordering the matrix did not run."""
    m = c.matrix
    have = [r for r in m.results if r.backend == "gtsam" and r.factor is not None]
    ran = {r.run.ordering for r in have}
    ref = m.result(m.reference)
    if ref.backend != "gtsam":
        return have
    for ordering in slam_gtsam.ORDERINGS:
        if ordering in ran:
            continue
        config = slam_gtsam.GtsamConfig(
            optimizer=ref.run.optimizer,
            ordering=ordering,  # type: ignore[arg-type]
            linear_solver=ref.run.solver,  # type: ignore[arg-type]
            prior=c.prior,
        )
        try:
            have.append(slam_gtsam.solve(c.dataset, config))
        except slam_gtsam.GtsamError:
            continue  # the figure shows what could be eliminated; the matrix judged the rest
    return have


def _ellipses(c: DatasetComparison, native: Result | None, ref: Result) -> Figure | None:
    """The ellipse figure, or None when either side has no marginals (a singular faulty AᵀA)."""
    if native is None or not np.all(np.isfinite(ref.state)):
        return None
    d = c.dataset
    pose_ids = spaced_ids(d.n_poses, ELLIPSE_POSES)
    landmark_ids = spaced_ids(d.n_landmarks, ELLIPSE_LANDMARKS)
    A, _ = linearize(d, start_point(d) if d.model == "linear" else native.state, prior=c.prior)
    try:
        native_blocks = native_marginals(A, d.layout, pose_ids, landmark_ids)
        gtsam_blocks = slam_gtsam.marginals(d, ref.state, pose_ids, landmark_ids, c.prior)
    except (RuntimeError, ValueError):
        return None
    return ellipse_figure(d, native_blocks, gtsam_blocks, native, ref)


def _conditioning_section(
    comparisons: Sequence[DatasetComparison], conditions: dict[str, Conditioning]
) -> list[str]:
    rows, paragraphs = [], []
    for c in comparisons:
        cond = conditions[c.dataset.name]
        qr, ne = cond.family(c.matrix.results, qr=True), cond.family(c.matrix.results, qr=False)
        qr_gauge = max((cond.gauge[k] for k in qr), default=np.nan)
        ne_gauge = max((cond.gauge[k] for k in ne), default=np.nan)
        qr_shape = max((cond.shape.get(k, np.nan) for k in qr), default=np.nan)
        ne_shape = max((cond.shape.get(k, np.nan) for k in ne), default=np.nan)
        ref_gauge = cond.gauge.get(c.matrix.reference, np.nan)
        rows.append(
            (
                c.dataset.name,
                f"{cond.cond_A:.2e}",
                f"{cond.cond_AtA:.2e}",
                f"{qr_gauge:.1e}",
                f"{ne_gauge:.1e}",
                f"{ref_gauge:.1e}",
                f"{qr_shape:.1e}",
                f"{ne_shape:.1e}",
            )
        )
        paragraphs.append(_conditioning_sentence(c, cond, qr_gauge, ne_gauge, qr_shape, ne_shape))
    header = (
        "dataset",
        "cond(A)",
        "cond(AᵀA)",
        "QR: max ‖r0‖ [m]",
        "AᵀA: max ‖r0‖ [m]",
        "reference ‖r0‖ [m]",
        "QR: max shape diff [m]",
        "AᵀA: max shape diff [m]",
    )
    eps = float(np.finfo(float).eps)
    return [
        "## Why QR on A is better conditioned than LU or Cholesky on AᵀA",
        "",
        "The normal equations AᵀA x = Aᵀb have the condition number cond(AᵀA) = cond(A)²; QR "
        "factors A itself and works with cond(A). A backward-stable solver's relative error is "
        f"about ε·cond (ε = {eps:.1e}), so LU or Cholesky of AᵀA can lose twice as many digits "
        "as QR of A. Here the ill-conditioned direction is known: every factor but the unit "
        "prior sees position differences only, so the map's rigid offset (the gauge) rests on "
        "the prior alone. The exact optimum puts pose 0 on the prior's mean (0, 0), so ‖r0‖ "
        "is each solver's error in that direction, while the shape (everything after "
        "subtracting each estimate's own pose 0) is well determined and agrees with GTSAM "
        "either way. Measured (QR: `qr`, `qr_colamd`; AᵀA: every other native solver; the "
        "reference is GTSAM's):",
        "",
        *md_table(header, rows),
        *[p + "\n" for p in paragraphs],
    ]


def _conditioning_sentence(
    c: DatasetComparison,
    cond: Conditioning,
    qr_gauge: float,
    ne_gauge: float,
    qr_shape: float,
    ne_shape: float,
) -> str:
    """One measured paragraph per dataset; its conclusion follows the numbers."""
    eps = float(np.finfo(float).eps)
    name = c.dataset.name
    if not (np.isfinite(qr_gauge) and np.isfinite(ne_gauge)):
        return f"- **{name}**: not every solver family ran (or finished), so no comparison."
    text = (
        f"- **{name}**: cond(A) ≈ {cond.cond_A:.2g}, so ε·cond(A) ≈ {eps * cond.cond_A:.1e} "
        f"and ε·cond(AᵀA) ≈ {eps * cond.cond_AtA:.1e}. QR lands pose 0 within "
        f"{qr_gauge:.1e} m of the origin, the AᵀA solvers within {ne_gauge:.1e} m"
    )
    if c.dataset.model == "bearing_range":
        text += (
            "; Gauss-Newton solves for a correction whose last step is tiny, so the final "
            "iterate carries the linear solver's error only in proportion to that step"
        )
    if qr_gauge * 3.0 < ne_gauge:
        text += (
            f": {ne_gauge / max(qr_gauge, 1e-300):.0f}× further, while both agree with GTSAM "
            f"on the shape to {max(qr_shape, ne_shape):.1e} m — the lesson, measured."
        )
    else:
        text += (
            f": no clear advantage for QR here (shape differences {qr_shape:.1e} vs "
            f"{ne_shape:.1e} m); the offset error is already at rounding level."
        )
    return text
