"""The records every check returns: a `Criterion` (a figure against its tolerance, with what
the tolerance was derived from), the `Check` they make up, per-variable distances, and the
text tables they print as."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ..tolerances import COST_FLOOR as COST_FLOOR

VariableKind = Literal["pose", "landmark"]
"""Which block of the state a variable belongs to."""


@dataclass(frozen=True)
class Criterion:
    """One pass/fail test: a measured value against its tolerance."""

    name: str
    """Short name shown in tables (``pose shape``, ``cost``)."""
    value: float
    """Measured figure, in `unit`; NaN when it could not be computed (which fails)."""
    tolerance: float
    """Largest value that passes, in `unit`."""
    unit: str = ""
    """Unit of `value` and `tolerance` (``m``), empty for relative figures."""
    detail: str = ""
    """Where the figure comes from, and what the tolerance was derived from."""
    judged: bool = True
    """False for a figure shown for people (metres, radians, relative chi2): it never
    decides the verdict."""
    accepted: bool | None = None
    """Set when the rule decided otherwise than ``value <= tolerance`` (a reference named as
    not optimal while the judged side is, `compare.checks.agreement`); None otherwise."""

    @property
    def passed(self) -> bool:
        """``value <= tolerance`` (a NaN value fails), unless `accepted` says otherwise; a
        figure that is not `judged` always passes."""
        if not self.judged:
            return True
        if self.accepted is not None:
            return self.accepted
        return bool(self.value <= self.tolerance)

    @property
    def result(self) -> str:
        """``ok``, ``FAIL``, ``named`` (accepted beyond its tolerance) or ``info``."""
        if not self.judged:
            return "info"
        if self.passed:
            return "named" if not bool(self.value <= self.tolerance) else "ok"
        return "FAIL"

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form (NaN becomes None)."""
        return {
            "name": self.name,
            "value": json_float(self.value),
            "tolerance": json_float(self.tolerance),
            "unit": self.unit,
            "passed": self.passed,
            "judged": self.judged,
            "result": self.result,
            "detail": self.detail,
        }


class Check:
    """What every check record shares (`Agreement`, `LinearizationCheck`, `IterationCheck`,
    `MarginalCheck`): a first side judged against a reference by criteria.

    Subclasses are frozen dataclasses with these three fields and a ``pretty_str()``.
    """

    a_label: str
    """What the first side is."""
    b_label: str
    """What the reference is."""
    criteria: tuple[Criterion, ...]
    """The pass/fail tests."""

    @property
    def passed(self) -> bool:
        """True when every criterion passed."""
        return all(c.passed for c in self.criteria)

    @property
    def failed(self) -> tuple[Criterion, ...]:
        """The criteria that did not pass."""
        return tuple(c for c in self.criteria if not c.passed)

    def pretty_str(self) -> str:
        """A readable table (each check its own)."""
        raise NotImplementedError

    def __str__(self) -> str:
        return self.pretty_str()

    def _header(self, disagreement: str, title: str = "") -> list[str]:
        """``<title> a vs b: AGREE`` (or ``disagreement``), then the criteria table."""
        verdict = "AGREE" if self.passed else disagreement
        prefix = f"{title} " if title else ""
        header = f"{prefix}{self.a_label} vs {self.b_label}: {verdict}"
        return [header, *format_criteria(self.criteria)]

    def _json_head(self) -> dict[str, Any]:
        """The JSON fields every check has: ``a``, ``b``, ``passed``, ``criteria``."""
        return {
            "a": self.a_label,
            "b": self.b_label,
            "passed": self.passed,
            "criteria": [c.to_json_dict() for c in self.criteria],
        }


@dataclass(frozen=True)
class VariableDifference:
    """Per-variable distances between two estimates over one kind of variable."""

    kind: VariableKind
    """Poses or landmarks."""
    count: int
    """Number of variables of this kind."""
    max_abs: float
    """Largest per-variable distance ``|a_i - b_i|`` [m] (Euclidean over x, y); 0 when empty."""
    rms: float
    """Root mean square of the per-variable distances [m]; 0 when empty."""
    worst_index: int | None
    """Index (within its kind) of the variable with the largest distance; None when empty."""

    def describe(self) -> str:
        """One phrase: ``max 1.2e-09 m at pose 17 of 1000, RMS 3.0e-10 m``."""
        if self.worst_index is None:
            return f"no {self.kind}s"
        return (
            f"max {self.max_abs:.2e} m at {self.kind} {self.worst_index} of {self.count}, "
            f"RMS {self.rms:.2e} m"
        )

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "kind": self.kind,
            "count": self.count,
            "max_abs": json_float(self.max_abs),
            "rms": json_float(self.rms),
            "worst_index": self.worst_index,
        }


def format_criteria(criteria: Sequence[Criterion], indent: str = "  ") -> list[str]:
    """Table lines (header first) for any criteria: name, value, tolerance, result, detail."""
    rows = [
        (
            c.name,
            _with_unit(c.value, c.unit),
            _with_unit(c.tolerance, c.unit) if c.judged else "-",
            c.result,
            c.detail,
        )
        for c in criteria
    ]
    return format_table(("criterion", "value", "tolerance", "result", "detail"), rows, indent)


def format_table(
    header: Sequence[str], rows: Sequence[Sequence[str]], indent: str = "  "
) -> list[str]:
    """Left-aligned text table lines, header first; the last column is not padded."""
    widths = [max(len(r[k]) for r in (header, *rows)) for k in range(len(header) - 1)]
    lines = []
    for row in (header, *rows):
        cells = "  ".join(cell.ljust(w) for cell, w in zip(row[:-1], widths, strict=True))
        lines.append(f"{indent}{cells}  {row[-1]}")
    return lines


def relative_cost_difference(cost_a: float, cost_b: float) -> float:
    """``|ca - cb| / max(|ca|, |cb|, COST_FLOOR)``; NaN when either cost is not finite."""
    if not (np.isfinite(cost_a) and np.isfinite(cost_b)):
        return float("nan")
    return float(abs(cost_a - cost_b) / max(abs(cost_a), abs(cost_b), COST_FLOOR))


def variable_difference(kind: VariableKind, d: np.ndarray) -> VariableDifference:
    """Max, RMS and argmax of the row norms of ``d`` (n, 2); NaN rows count as worst."""
    n = int(d.shape[0])
    if n == 0:
        return VariableDifference(kind, 0, 0.0, 0.0, None)
    dist = np.linalg.norm(d, axis=1)
    nan = np.isnan(dist)
    worst = int(np.flatnonzero(nan)[0]) if nan.any() else int(np.argmax(dist))
    return VariableDifference(
        kind=kind,
        count=n,
        max_abs=float(dist[worst]),
        rms=float(np.sqrt(np.mean(dist**2))),
        worst_index=worst,
    )


def worst_phrase(diff: VariableDifference) -> str:
    if diff.worst_index is None:
        return f"no {diff.kind}s"
    return f"worst {diff.kind} {diff.worst_index} of {diff.count}, RMS {diff.rms:.2e} m"


def _with_unit(value: float, unit: str) -> str:
    text = f"{value:.2e}" if np.isfinite(value) else "nan"
    return f"{text} {unit}" if unit else text


def json_float(v: float) -> float | None:
    """``float(v)``, or None for NaN and infinities (JSON has neither)."""
    return float(v) if np.isfinite(v) else None
