"""The scaling report as text tables and a log-log plot."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .model import ScalingReport


def _fmt_s(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    if seconds >= 100:
        return f"{seconds:.0f}"
    if seconds >= 1:
        return f"{seconds:.2f}"
    if seconds >= 0.01:
        return f"{seconds:.3f}"
    return f"{seconds:.1e}"


_TABLE_PHASES = frozenset(
    {"load", "build", "linearize", "ordering", "solve", "end_to_end", "pipeline", "gn.total"}
)


def _split(phases: Mapping[str, float]) -> str:
    """Where the solve time goes: the solver's own phases not already in the table."""
    parts = [
        f"{k.split('.', 1)[-1]} {_fmt_s(v)}"
        for k, v in phases.items()
        if k not in _TABLE_PHASES and k != "solve_per_iteration"
    ]
    return ", ".join(parts)


def render_text(report: ScalingReport) -> str:
    """Tables per model and rung, the slopes, the targets (`ScalingReport.text`)."""
    lines = [report.machine.header(), ""]
    for model in report.config.models:
        problems = [p for p in report.problems if p.model == model]
        if not problems:
            continue
        lines.append(f"{model}: times [s] (median), peak RSS [MiB]")
        for p in problems:
            lines.append(
                f"  {p.target:>9,}: {p.n_poses:,} poses, {p.n_landmarks:,} landmarks, "
                f"{p.n_measurements:,} measurements, A {p.n_rows:,} x {p.n_cols:,}"
            )
            cols = ("load", "build", "linear.", "order.", "solve", "e2e", "peak")
            header = f"    {'series':<18} " + " ".join(f"{c:>7}" for c in cols)
            header += f" {'nnz':>11} {'it':>3}  split of solve"
            lines.append(header)
            for r in (r for r in report.runs if r.model == model and r.target == p.target):
                if not r.ok:
                    lines.append(f"    {r.series:<18} {r.status}: {r.reason}")
                    continue
                ph = r.phases
                peak = f"{r.peak_rss_bytes / 2**20:,.0f}" if r.peak_rss_bytes else "-"
                lines.append(
                    f"    {r.series:<18} {_fmt_s(ph.get('load')):>7} {_fmt_s(ph.get('build')):>7} "
                    f"{_fmt_s(ph.get('linearize')):>7} {_fmt_s(ph.get('ordering')):>7} "
                    f"{_fmt_s(ph.get('solve')):>7} {_fmt_s(ph.get('end_to_end')):>7} {peak:>7} "
                    f"{(f'{r.factor_nnz:,}' if r.factor_nnz else '-'):>11} "
                    f"{(r.iterations if r.iterations is not None else '-')!s:>3}  {_split(ph)}"
                )
        lines.append("")
    slopes = report.slopes()
    if slopes:
        lines.append("log-log slopes (t ∝ n^s; all rungs / three largest):")
        for s in slopes:
            top = f"{s.slope_top:.2f}" if s.slope_top is not None else "-"
            lines.append(
                f"  {s.model:<13} {s.backend}:{s.method:<10} {s.phase:<11} "
                f"{s.slope:5.2f} / {top:>5}  ({s.points} rungs)"
            )
        lines.append("")
    targets = report.targets()
    if targets:
        lines.append("targets:")
        for t in targets:
            mark = "PASS" if t["passed"] else "MISS"
            value = t["value"]
            if value is None:
                shown = "-"
            elif "bytes" in t["detail"]:
                shown = f"{value / 2**30:.2f} GiB (limit {t['limit'] / 2**30:.0f} GiB)"
            else:
                shown = f"{value:.3g} (limit {t['limit']:.3g})"
            lines.append(f"  [{mark}] {t['name']}: {shown}; {t['detail']}")
    return "\n".join(lines).rstrip() + "\n"


def plot_report(report: ScalingReport, path: Path) -> Path:
    """Write the log-log PNG of times and peak memory (`ScalingReport.plot`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    models = [m for m in report.config.models if any(p.model == m for p in report.problems)]
    fig, axes = plt.subplots(1, len(models) + 1, figsize=(6.5 * (len(models) + 1), 5.5))
    axes = np.atleast_1d(axes)
    for ax, model in zip(axes, models, strict=False):
        for backend, phase, style in (
            ("native", "build", "k--"),
            ("gtsam", "build", "r--"),
            ("gtsam", "linearize", "r:"),
        ):
            pts = report.pooled_points(model, backend, phase)
            if pts:
                n, t = zip(*pts, strict=True)
                ax.loglog(n, t, style, marker="s", ms=4, label=f"{backend} {phase}")
        for s in sorted({r.series for r in report.runs if r.model == model and r.ok}):
            pts = report.series_points(model, s, "solve")
            if pts:
                n, t = zip(*pts, strict=True)
                ax.loglog(
                    n,
                    t,
                    "-" if s.startswith("native") else "-.",
                    marker="o",
                    ms=4,
                    label=f"{s} solve",
                )
        ax.set_title(f"{model}: time per phase")
        ax.set_xlabel("measurements")
        ax.set_ylabel("seconds (median)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    ax = axes[-1]
    for model in models:
        for s in sorted({r.series for r in report.runs if r.model == model and r.ok}):
            pts = report.series_points(model, s, "peak_rss")
            if pts:
                n, m = zip(*pts, strict=True)
                ax.loglog(
                    n,
                    np.asarray(m) / 2**30,
                    "-" if model == "linear" else "--",
                    marker=".",
                    label=f"{model} {s}",
                )
    ax.set_title("peak RSS of each child")
    ax.set_xlabel("measurements")
    ax.set_ylabel("GiB")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
