"""The agreement matrix's summary table: one row per result against the reference, the
rule's decrement and separation (standard deviations), then the figures for people."""

from __future__ import annotations

from collections.abc import Sequence

from .agreement import Agreement, Criterion, format_table

SUMMARY_COLUMNS = (
    ("optimality", "λ [σ]"),
    ("separation", "s [σ]"),
    ("pose shape", "pose shape [m]"),
    ("landmark shape", "landmark shape [m]"),
    ("offset", "offset [m]"),
    ("cost rel", "cost rel"),
)
"""The summary table's columns: the rule's decrement and separation (in standard
deviations), then the figures for people; the verdict comes from the rule's rows."""


def summary_table(agreements: Sequence[Agreement]) -> list[str]:
    rows = []
    for a in agreements:
        by_name = {c.name: c for c in a.criteria}
        named = [c.name for c in a.named]
        verdict = "ok" if a.passed else "FAIL: " + ", ".join(c.name for c in a.failed)
        if a.passed and named:
            verdict += f" ({a.b_label} named: {', '.join(named)})"
        rows.append(
            (
                a.a_label,
                *(f"{by_name[name].value:.2e}" for name, _ in SUMMARY_COLUMNS),
                verdict,
            )
        )
    header = ("versus reference", *(title for _, title in SUMMARY_COLUMNS), "verdict")
    return format_table(header, rows)


def worst_shape(agreements: Sequence[Agreement]) -> float:
    return max(max(a.pose_shape.max_abs, a.landmark_shape.max_abs) for a in agreements)


def figures(criteria: Sequence[Criterion]) -> str:
    return ", ".join(f"{c.name} {c.value:.2e}" for c in criteria if c.name != "factor count")
