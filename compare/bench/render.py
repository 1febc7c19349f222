"""The bench report as text or Markdown, and the notes that explain its numbers."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .report import BenchReport, DatasetBench, MethodBench


_SUPERLU_ORDERING = {"lu": "NATURAL", "lu_mmd": "MMD_AT_PLUS_A"}

CLEARLY_FASTER = 0.8
"""The ordering note blames COLAMD's fill for a slowdown only when another SuperLU ordering
is at least 20% faster: repeat-to-repeat noise on this shared VM is ~5-10%."""


def ordering_notes(rows: Sequence[MethodBench]) -> list[str]:
    """The COLAMD explanation, with this dataset's numbers when they were measured."""
    by = {r.method: r for r in rows if r.factor_nnz is not None and r.time is not None}
    colamd = by.get("lu_colamd")
    if colamd is None:
        return []
    assert colamd.factor_nnz is not None
    assert colamd.time is not None
    others = [by[m] for m in ("lu", "lu_mmd") if m in by]
    parts = [f"{colamd.factor_nnz:,} with COLAMD"]
    parts += [f"{r.factor_nnz:,} with {_SUPERLU_ORDERING[r.method]}" for r in others]
    text = (
        "splu(AᵀA, permc_spec='COLAMD') orders the columns for (AᵀA)ᵀ(AᵀA), not for the "
        f"symmetric AᵀA: nnz(U) = {' vs '.join(parts)}."
    )
    least = min(others, key=lambda r: r.factor_nnz or 0, default=None)
    if least is not None and least.factor_nnz:
        ratio = colamd.factor_nnz / least.factor_nnz
        text += f" COLAMD's U holds {ratio:.2f}x the non-zeros of {least.method}'s."
        faster = [
            r
            for r in others
            if r.time is not None and r.time.median < CLEARLY_FASTER * colamd.time.median
        ]
        if faster and ratio >= 1.5:
            best = min(faster, key=lambda r: r.time.median)  # type: ignore[union-attr]
            assert best.time is not None
            text += (
                " That fill and its flops, not reordering overhead, are why lu_colamd "
                f"({_fmt_s(colamd.time.median)}) is slower than {best.method} "
                f"({_fmt_s(best.time.median)}) here."
            )
        elif ratio >= 1.5:
            text += (
                f" lu_colamd ({_fmt_s(colamd.time.median)}) is still the fastest SuperLU "
                "ordering here: at this size computing the better ordering costs more than "
                "the fill it saves."
            )
    text += (
        " MMD_AT_PLUS_A (lu_mmd) and CHOLMOD's AMD/METIS order for AᵀA itself; SPQR's COLAMD "
        "orders the columns of A, which is right for QR."
    )
    return [text]


def _fmt_s(seconds: float) -> str:
    if seconds >= 100:
        return f"{seconds:.0f} s"
    if seconds >= 1:
        return f"{seconds:.2f} s"
    return f"{seconds * 1e3:.1f} ms"


def _fmt_n(n: int | None) -> str:
    return "-" if n is None else f"{n:,}"


def _table(headers: Sequence[str], rows: Sequence[Sequence[str]], markdown: bool) -> list[str]:
    if markdown:
        lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return lines
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return [fmt.format(*headers).rstrip()] + [fmt.format(*r).rstrip() for r in rows]


def _method_rows(rows: Sequence[MethodBench]) -> list[list[str]]:
    out = []
    for m in rows:
        if m.time is None:
            out.append([m.method, "skipped", "", "", "", "", "", m.skipped or ""])
            continue
        phases = ", ".join(
            f"{k} {_fmt_s(v.median)}" for k, v in m.phases.items() if k not in ("total",)
        )
        out.append(
            [
                m.method,
                _fmt_s(m.time.median),
                _fmt_s(m.time.min),
                _fmt_s(m.time.max),
                _fmt_s(m.time.mean),
                _fmt_n(m.factor_nnz),
                "-" if m.iterations is None else str(m.iterations),
                phases,
            ]
        )
    return out


def render(report: BenchReport, *, markdown: bool) -> str:
    """Everything as plain text or Markdown (`BenchReport.text`, `BenchReport.markdown`)."""
    lines: list[str] = []
    if markdown:
        lines += [_heading(2, "Benchmark", True), "", "```text", *report.machine.header_lines()]
        lines += ["```", ""]
    else:
        lines += [report.machine.header(), ""]
    for d in report.datasets:
        lines += _dataset_lines(d, report.config.repeats, markdown)
    if markdown:
        lines += [_heading(3, "Course format", True), "", "```text"]
        lines += [report.course_table().rstrip(), "```"]
    else:
        lines += ["course format:", report.course_table()]
    return "\n".join(lines).rstrip() + "\n"


def _heading(level: int, text: str, markdown: bool) -> str:
    return f"{'#' * level} {text}" if markdown else text


def _section(title: str, plain_title: str, markdown: bool) -> list[str]:
    """A table's title: a level-4 heading and a blank line, or the plain title."""
    return [_heading(4, title, True), ""] if markdown else [plain_title]


def _dataset_lines(d: DatasetBench, repeats: int, markdown: bool) -> list[str]:
    """One dataset: sizes, build phases, method tables, fill-in, end to end, notes."""
    s = d.sizes
    lines = [
        _heading(3, d.name, markdown)
        + f" ({d.model}: {s['n_poses']} poses, {s['n_landmarks']} landmarks, "
        f"{s['n_measurements']:,} measurements; A {s['n_rows']:,} x {s['n_cols']:,}, "
        f"nnz(A) {s['nnz_A']:,}; {repeats} repeats)"
    ]
    if markdown:
        lines.append("")
    build = ", ".join(
        f"{k} {_fmt_s(v.median)} [{_fmt_s(v.min)}, {_fmt_s(v.max)}]" for k, v in d.phases.items()
    )
    lines += [f"build phases (median [min, max]): {build}", ""]
    headers = ["method", "median", "min", "max", "mean", "nnz factor", "iter", "phases (median)"]
    for title, rows in (("native solvers", d.native), ("GTSAM configurations", d.gtsam)):
        if rows:
            lines += _section(title, f"{title}:", markdown)
            lines += [*_table(headers, _method_rows(rows), markdown), ""]
    lines += _fill_in_lines(d, markdown)
    lines += _end_to_end_lines(d, markdown)
    lines += [f"{'- ' if markdown else ''}note: {note}" for note in d.notes]
    if d.notes:
        lines.append("")
    return lines


def _fill_in_lines(d: DatasetBench, markdown: bool) -> list[str]:
    fill = d.fill_in()
    if not fill:
        return []
    lines = _section("fill-in", "fill-in (nnz of the triangular factor):", markdown)
    rows = [
        [
            r["backend"],
            r["method"]
            + (
                f" (and {len(r['configurations']) - 1} more)"
                if len(r["configurations"]) > 1
                else ""
            ),
            r["ordering"],
            r["factor"] or "-",
            _fmt_n(r["factor_nnz"]),
            f"{r['fill_ratio']:.2f}x" if r["fill_ratio"] is not None else "-",
        ]
        for r in fill
    ]
    headers = ["backend", "method", "ordering", "factor", "nnz", "vs nnz(triu(AᵀA))"]
    lines += _table(headers, rows, markdown)
    if markdown:
        lines.append("")
    base = d.sizes["nnz_information"]
    lines += [f"(nnz(triu(AᵀA)) = {base:,}: the least a Cholesky-type factor can hold)", ""]
    return lines


def _end_to_end_lines(d: DatasetBench, markdown: bool) -> list[str]:
    if not d.end_to_end:
        return []
    lines = _section("end to end", "end to end (load -> build -> solve):", markdown)
    rows = [
        [e.backend, e.method, _fmt_s(e.time.median), _fmt_s(e.time.min), _fmt_s(e.time.max)]
        for e in d.end_to_end
    ]
    lines += _table(["backend", "method", "median", "min", "max"], rows, markdown)
    if markdown:
        lines.append("")
    bullet = "- " if markdown else ""
    lines += [
        f"{bullet}GTSAM {r['gtsam']} / native {r['native']}: {r['ratio']:.1f}x" for r in d.ratios()
    ]
    return [*lines, ""]
