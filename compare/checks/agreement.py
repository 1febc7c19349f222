"""Do two estimates of the same problem agree? `agree`, `assert_agreement` and the records.

Every factor but the prior depends on position differences only, so the map's rigid
offset (the gauge) is weakly determined while its shape is not. The two are judged
separately::

    d_i     = a_i - b_i                              raw difference of variable i [m]
    o       = a_r0 - b_r0                            offset: translation of pose 0, (2,) [m]
    s_i     = (a_i - a_r0) - (b_i - b_r0) = d_i - o  shape difference of variable i [m]
    t       = mean_i d_i                             mean translation (reported) [m]
    extent  = max_i |b_i - b_r0|                     size of the reference map [m]

with ``i`` over all poses and landmarks and ``r0`` pose 0, so every raw difference splits
exactly into ``d_i = o + s_i``: a fault that moves one landmark shows in the shape only, a
solver that lands the whole map elsewhere in the offset only. Criteria (`Tolerances`
holds the limits)::

    pose shape       max over poses     |s_i|  <= shape_abs + shape_rel * extent
    landmark shape   max over landmarks |s_i|  <= shape_abs + shape_rel * extent
    offset           |o|                       <= offset_abs
    cost             |ca - cb| / max(|ca|, |cb|, COST_FLOOR) <= cost_rel

The offset's detail also shows the mean translation ``t`` and ``|r0|`` of each estimate
(how far each solver let the map drift from the prior's origin).

Distances are Euclidean per variable (a 2-vector), in metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from native.schema.dataset import Result

from ..tolerances import COST_FLOOR, Tolerances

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
    """Where the figure comes from (the worst variable, the two costs, ...)."""

    @property
    def passed(self) -> bool:
        """``value <= tolerance``; a NaN value fails."""
        return bool(self.value <= self.tolerance)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form (NaN becomes None)."""
        return {
            "name": self.name,
            "value": json_float(self.value),
            "tolerance": float(self.tolerance),
            "unit": self.unit,
            "passed": self.passed,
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


@dataclass(frozen=True)
class Agreement(Check):
    """The verdict of `agree`: every criterion, and the figures behind them."""

    a_label: str
    """Label of the first estimate (``native:qr_colamd``)."""
    b_label: str
    """Label of the second estimate, the reference."""
    criteria: tuple[Criterion, ...]
    """Pose shape, landmark shape, offset and cost, in that order."""
    poses: VariableDifference
    """Raw pose differences ``a_i - b_i`` (shape and offset together)."""
    landmarks: VariableDifference
    """Raw landmark differences."""
    pose_shape: VariableDifference
    """Pose differences with each estimate's own pose 0 subtracted."""
    landmark_shape: VariableDifference
    """Landmark differences with each estimate's own pose 0 subtracted."""
    offset: tuple[float, float]
    """Translation of pose 0 from the reference to the first estimate, ``a_r0 - b_r0``
    (dx, dy) [m]: the gauge difference, judged by ``offset_abs``."""
    translation: tuple[float, float]
    """Mean of ``a_i - b_i`` over all variables, (dx, dy) [m] (equals `offset` for a pure
    rigid translation; reported, not judged)."""
    r0_a: tuple[float, float]
    """Pose 0 of the first estimate [m]; its distance from the prior's origin is the gauge."""
    r0_b: tuple[float, float]
    """Pose 0 of the second estimate [m]."""
    extent: float
    """Largest distance of a variable from pose 0 in the reference [m] (scales `shape_rel`)."""
    cost_a: float
    """Final cost of the first estimate."""
    cost_b: float
    """Final cost of the second estimate."""
    tolerances: Tolerances
    """The limits the criteria were judged with."""

    def pretty_str(self) -> str:
        """A readable table: a header line, one row per criterion, the raw differences."""
        lines = self._header(f"DISAGREE ({len(self.failed)} failed)")
        lines.append(
            f"  raw difference (shape + offset): poses {self.poses.describe()}; "
            f"landmarks {self.landmarks.describe()}"
        )
        return "\n".join(lines)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form holding the same figures as `pretty_str`."""
        return {
            **self._json_head(),
            "poses": self.poses.to_json_dict(),
            "landmarks": self.landmarks.to_json_dict(),
            "pose_shape": self.pose_shape.to_json_dict(),
            "landmark_shape": self.landmark_shape.to_json_dict(),
            "offset": [json_float(v) for v in self.offset],
            "translation": [json_float(v) for v in self.translation],
            "r0_a": [json_float(v) for v in self.r0_a],
            "r0_b": [json_float(v) for v in self.r0_b],
            "extent": json_float(self.extent),
            "cost_a": json_float(self.cost_a),
            "cost_b": json_float(self.cost_b),
            "tolerances": self.tolerances.to_json_dict(),
        }


def agree(a: Result, b: Result, tol: Tolerances | None = None) -> Agreement:
    """Compare estimate ``a`` against reference ``b``.

    Parameters
    ----------
    a, b : native.schema.dataset.Result
        Two estimates of the same problem (same model, same numbers of poses and
        landmarks). ``b`` is the reference: it sets the map extent for `shape_rel`.
    tol : Tolerances, optional
        Limits; the defaults when omitted.

    Returns
    -------
    Agreement
        ``passed`` is true when every criterion holds; ``pretty_str()`` is the table.

    Raises
    ------
    ValueError
        When the two results are not estimates of the same problem (one line).
    """
    tol = Tolerances() if tol is None else tol
    _check_same_problem(a, b)
    traj_a, traj_b = a.trajectory, b.trajectory
    lms_a, lms_b = a.landmarks, b.landmarks
    r0_a, r0_b = traj_a[0], traj_b[0]

    poses = _variable_difference("pose", traj_a - traj_b)
    landmarks = _variable_difference("landmark", lms_a - lms_b)
    pose_shape = _variable_difference("pose", (traj_a - r0_a) - (traj_b - r0_b))
    landmark_shape = _variable_difference("landmark", (lms_a - r0_a) - (lms_b - r0_b))

    offset = r0_a - r0_b
    translation = np.concatenate([traj_a - traj_b, lms_a - lms_b]).mean(axis=0)
    extent = float(np.linalg.norm(np.concatenate([traj_b, lms_b]) - r0_b, axis=1).max())
    criteria = _criteria(
        a, b, tol, (pose_shape, landmark_shape), offset, translation, (r0_a, r0_b), extent
    )
    return Agreement(
        a_label=a.label,
        b_label=b.label,
        criteria=criteria,
        poses=poses,
        landmarks=landmarks,
        pose_shape=pose_shape,
        landmark_shape=landmark_shape,
        offset=(float(offset[0]), float(offset[1])),
        translation=(float(translation[0]), float(translation[1])),
        r0_a=(float(r0_a[0]), float(r0_a[1])),
        r0_b=(float(r0_b[0]), float(r0_b[1])),
        extent=extent,
        cost_a=float(a.cost),
        cost_b=float(b.cost),
        tolerances=tol,
    )


def _criteria(
    a: Result,
    b: Result,
    tol: Tolerances,
    shapes: tuple[VariableDifference, VariableDifference],
    offset: np.ndarray,
    translation: np.ndarray,
    r0: tuple[np.ndarray, np.ndarray],
    extent: float,
) -> tuple[Criterion, ...]:
    """`agree`'s criteria: pose shape, landmark shape, offset, cost (module docstring)."""
    pose_shape, landmark_shape = shapes
    shape_tol = tol.shape_tolerance(extent)
    shape_note = f"tol {tol.shape_abs:.0e} + {tol.shape_rel:.0e} x extent {extent:.3g} m"
    return (
        Criterion(
            "pose shape",
            pose_shape.max_abs,
            shape_tol,
            "m",
            f"{_worst(pose_shape)}; {shape_note}",
        ),
        Criterion(
            "landmark shape",
            landmark_shape.max_abs,
            shape_tol,
            "m",
            f"{_worst(landmark_shape)}; {shape_note}",
        ),
        Criterion(
            "offset",
            float(np.hypot(*offset)),
            tol.offset_abs,
            "m",
            f"r0 moved ({offset[0]:.2e}, {offset[1]:.2e}) m; mean translation "
            f"({translation[0]:.2e}, {translation[1]:.2e}) m; "
            f"|r0| {np.hypot(*r0[0]):.2e} / {np.hypot(*r0[1]):.2e} m",
        ),
        Criterion(
            "cost",
            relative_cost_difference(a.cost, b.cost),
            tol.cost_rel,
            "",
            f"relative; cost {a.cost:.10g} vs {b.cost:.10g}",
        ),
    )


def assert_agreement(a: Result, b: Result, tol: Tolerances | None = None) -> Agreement:
    """`agree`, raising ``AssertionError`` with the table when any criterion fails.

    Returns the `Agreement` when everything passes, so a test can print its figures.
    """
    agreement = agree(a, b, tol)
    if not agreement.passed:
        raise AssertionError("estimates disagree\n" + agreement.pretty_str())
    return agreement


def format_criteria(criteria: Sequence[Criterion], indent: str = "  ") -> list[str]:
    """Table lines (header first) for any criteria: name, value, tolerance, result, detail."""
    rows = [
        (
            c.name,
            _with_unit(c.value, c.unit),
            _with_unit(c.tolerance, c.unit),
            "ok" if c.passed else "FAIL",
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


def _variable_difference(kind: VariableKind, d: np.ndarray) -> VariableDifference:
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


def _worst(diff: VariableDifference) -> str:
    if diff.worst_index is None:
        return f"no {diff.kind}s"
    return f"worst {diff.kind} {diff.worst_index} of {diff.count}, RMS {diff.rms:.2e} m"


def _check_same_problem(a: Result, b: Result) -> None:
    if a.model != b.model:
        raise ValueError(f"cannot compare a {a.model} estimate with a {b.model} one")
    if a.trajectory.shape != b.trajectory.shape or a.landmarks.shape != b.landmarks.shape:
        raise ValueError(
            f"{a.label} has {len(a.trajectory)} poses and {len(a.landmarks)} landmarks, "
            f"{b.label} has {len(b.trajectory)} and {len(b.landmarks)}: not the same problem"
        )
    if len(a.trajectory) == 0:
        raise ValueError("cannot compare estimates without poses")


def _with_unit(value: float, unit: str) -> str:
    text = f"{value:.2e}" if np.isfinite(value) else "nan"
    return f"{text} {unit}" if unit else text


def json_float(v: float) -> float | None:
    """``float(v)``, or None for NaN and infinities (JSON has neither)."""
    return float(v) if np.isfinite(v) else None
