"""The fault catalogue: typical implementation mistakes, each with the factor types a
correct diagnosis must name (``slam-xcheck compare --list-faults``).

Adding a fault is a one-place change here (its `Fault` entry) plus its faulty step in
`compare.faults.linearization`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

from native.schema.results import MODELS, FactorKind, Model

from ..checks.agreement import format_table
from ..errors import UsageError

FaultName = Literal[
    "jacobian_sign",
    "sigma_inverse",
    "correlation_ignored",
    "bearing_unwrapped",
    "landmark_off_by_one",
    "bearing_range_swapped",
    "missing_prior",
    "odometry_reversed",
]
"""Name of a fault in the catalogue (``--inject NAME``)."""

FAULT_NAMES: tuple[str, ...] = get_args(FaultName)


class UnknownFault(UsageError):
    """A fault name not in the catalogue; the message lists the known ones."""


@dataclass(frozen=True)
class Fault:
    """One typical implementation fault."""

    name: FaultName
    """Catalogue name (``--inject NAME``)."""
    title: str
    """The mistake in a few words, for tables."""
    mistake: str
    """What the faulty code does, for teachers showing what each mistake looks like."""
    factor_kinds: tuple[FactorKind, ...]
    """Factor types whose linearization the fault changes: a correct diagnosis names
    exactly these."""
    models: tuple[Model, ...] = MODELS
    """Measurement models the fault can occur in; elsewhere it is "not applicable"."""
    shows_when: str = ""
    """Condition on the data for the fault to change anything ("" when it always does)."""

    def applies_to(self, model: str) -> bool:
        """Whether the fault exists in code for ``model``."""
        return model in self.models


FAULTS: dict[str, Fault] = {
    f.name: f
    for f in (
        Fault(
            "jacobian_sign",
            "sign error in one Jacobian entry",
            "the observation Jacobian's entry (0, 0) has the wrong sign: d(l-r)_x/dr_x = +1 "
            "(linear), d bearing/d r_x = -dy/q (bearing-range)",
            ("landmark",),
        ),
        Fault(
            "sigma_inverse",
            "Σ⁻¹ used instead of Σ^{-1/2}",
            "whitens every measurement with the information matrix Σ⁻¹ instead of its "
            "square root, so AᵀA holds Σ⁻² (the prior keeps its identity weight)",
            ("odometry", "landmark"),
        ),
        Fault(
            "correlation_ignored",
            "correlation of Σ ignored",
            "whitens with diag(1/σx, 1/σy), dropping the off-diagonal of Σ",
            ("odometry", "landmark"),
            shows_when="a covariance with non-zero correlation",
        ),
        Fault(
            "bearing_unwrapped",
            "bearing residual not wrapped",
            "uses z_bearing - h_bearing as is: a measured bearing stored below -π reads as "
            "an error of almost 2π",
            ("landmark",),
            models=("bearing_range",),
            shows_when="a bearing residual beyond ±π (measured bearings not wrapped)",
        ),
        Fault(
            "landmark_off_by_one",
            "off-by-one landmark index",
            "looks landmarks up as landmarks[idx - 1], treating 0-based indices as 1-based; "
            "numpy's index -1 silently wraps landmark 0 to the last one",
            ("landmark",),
        ),
        Fault(
            "bearing_range_swapped",
            "bearing and range swapped",
            "predicts (range, bearing) with the Jacobian rows in that order, against "
            "measurements stored as (bearing, range)",
            ("landmark",),
            models=("bearing_range",),
        ),
        Fault(
            "missing_prior",
            "missing prior",
            "never writes the prior rows A[0:2, 0:2] = I: the rows stay zero and the map's "
            "offset is undetermined (AᵀA singular)",
            ("prior",),
        ),
        Fault(
            "odometry_reversed",
            "odometry measured t -> t-1",
            "predicts odometry as r_t - r_{t+1} (Jacobian [I, -I]) while the file stores "
            "r_{t+1} - r_t",
            ("odometry",),
        ),
    )
}
"""The catalogue, in display order."""

assert tuple(FAULTS) == FAULT_NAMES


def get_fault(name: str) -> Fault:
    """The catalogue entry ``name``; `UnknownFault` (one line, listing all) otherwise."""
    try:
        return FAULTS[name]
    except KeyError:
        raise UnknownFault(
            f"unknown fault {name!r}; choose one of {', '.join(FAULT_NAMES)} (--list-faults)"
        ) from None


def catalogue_table() -> str:
    """The catalogue as a plain-text table (``slam-xcheck compare --list-faults``)."""
    header = ("fault", "models", "factor types", "mistake")
    rows: list[tuple[str, str, str, str]] = [
        (
            f.name,
            ", ".join(f.models),
            ", ".join(f.factor_kinds),
            f.mistake + (f" [shows only with {f.shows_when}]" if f.shows_when else ""),
        )
        for f in FAULTS.values()
    ]
    from .pose_graph import POSE_GRAPH_FAULTS  # the pose-graph part of the catalogue

    rows += [
        (
            f.name,
            "pose graphs",
            ", ".join(f.factor_kinds),
            f.mistake + (f" [shows only with {f.shows_when}]" if f.shows_when else ""),
        )
        for f in POSE_GRAPH_FAULTS.values()
    ]
    return "\n".join(format_table(header, rows, indent=""))
