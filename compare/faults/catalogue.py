"""The fault catalogue: every typical implementation mistake the checker injects, once, each
saying which problems it applies to in the problem model (`compare.problem`) and which
factor kinds a correct diagnosis must name (``slam-xcheck compare --list-faults``).

A fault is a mistake in one family of code: the course's (robot ``position`` variables, the
injection of `compare.faults.linearization` and `compare.faults.injection`) or an SE(2)
pose graph's (``pose`` variables, `compare.faults.pose_graph`). It applies to a problem whose
pose variables are of that kind and that has factors of at least one of the kinds it
changes::

    applies(fault, problem)  <=>  problem.poses.kind == fault.variables
                                  and some factor block of fault.factors has count > 0
                                  and problem.poses.count >= fault.min_poses

Anything else is refused (`check_applies`, one line naming the fault, the dataset and why).

Adding a fault is a one-place change here (its `Fault` entry) plus its faulty step in
`compare.faults.linearization` (course) or `compare.faults.pose_graph` (pose graphs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, get_args

from ..errors import UsageError
from ..problem.model import FactorKind, VariableKind

if TYPE_CHECKING:
    from ..problem import Problem

FaultName = Literal[
    # the course's code (robot positions)
    "jacobian_sign",
    "sigma_inverse",
    "correlation_ignored",
    "bearing_unwrapped",
    "landmark_off_by_one",
    "bearing_range_swapped",
    "missing_prior",
    "odometry_reversed",
    # an SE(2) pose graph's code (poses with headings)
    "between_transposed",
    "heading_unwrapped",
    "jr_inverse_dropped",
    "landmark_xy_sign",
    "information_order",
    "gauge_wrong_pose",
]
"""Name of a fault in the catalogue (``--inject NAME``)."""

FAULT_NAMES: tuple[str, ...] = get_args(FaultName)

DIAGNOSIS_KIND: dict[VariableKind, dict[FactorKind, str]] = {
    "position": {
        "prior": "prior",
        "displacement": "odometry",
        "landmark": "landmark",
        "bearing_range": "landmark",
    },
    "pose": {
        "prior": "prior",
        "relative_pose": "relative_pose",
        "landmark_in_frame": "landmark_xy",
        "bearing_range": "bearing_range",
    },
}
"""The problem model's factor kind as the per-factor linearization check of each family names
it (`native.schema.results.FactorKind` for the course, `compare.checks.pose_graph_linearization
.KINDS` for pose graphs): the names a diagnosis must give."""

FAMILY: dict[VariableKind, str] = {
    "position": "the course's code",
    "pose": "pose-graph code",
    "landmark": "landmark code",
}
"""Whose code a fault of each variable kind is a mistake of, for messages."""
VARIABLE_WORDS: dict[VariableKind, str] = {
    "position": "robot positions without heading",
    "pose": "SE(2) poses with headings",
    "landmark": "landmarks",
}
"""A problem's pose variables of each kind, in words."""


class UnknownFault(UsageError):
    """A fault name not in the catalogue; the message lists the known ones."""


@dataclass(frozen=True)
class Fault:
    """One typical implementation fault, of the course's code or of SE(2) pose-graph code."""

    name: FaultName
    """Catalogue name (``--inject NAME``)."""
    title: str
    """The mistake in a few words, for tables."""
    mistake: str
    """What the faulty code does, for teachers showing what each mistake looks like."""
    variables: VariableKind
    """The pose variables of the code the mistake is in: ``position`` (the course) or
    ``pose`` (SE(2) pose graphs). It applies only to problems with these."""
    factors: tuple[FactorKind, ...]
    """Factor kinds (`compare.problem.FactorKind`) whose linearization the fault changes; it
    applies to a problem with factors of at least one of them."""
    block: str = ""
    """What the linearization check's diagnosis names for it (a column, the residual, Ω, the
    structure); "" where the course's check names the factor kind only."""
    shows_when: str = ""
    """Condition on the data for the fault to change anything ("" when it always does)."""
    min_poses: int = 1
    """Fewest poses the mistake needs (2: the gauge held on pose 1 instead of 0)."""

    @property
    def factor_kinds(self) -> tuple[str, ...]:
        """The factor kinds a correct diagnosis names, in the linearization check's own words
        (`DIAGNOSIS_KIND`): ``odometry`` for the course's ``displacement``, ``landmark_xy`` for
        a pose graph's ``landmark_in_frame``."""
        names = DIAGNOSIS_KIND[self.variables]
        return tuple(dict.fromkeys(names[k] for k in self.factors))

    @property
    def models(self) -> tuple[str, ...]:
        """Where the fault can occur, in words of the datasets: the course's measurement models
        whose observations are among `factors` (``linear``: ``landmark``; ``bearing_range``),
        or ``pose_graph``."""
        if self.variables == "pose":
            return ("pose_graph",)
        observation = {"linear": "landmark", "bearing_range": "bearing_range"}
        shared = set(self.factors) & {"prior", "displacement"}
        return tuple(m for m, k in observation.items() if shared or k in self.factors)

    def where(self) -> str:
        """``position variables; displacement, landmark or bearing_range factors``."""
        return f"{self.variables} variables; {_either(self.factors)} factors" + (
            f"; >= {self.min_poses} poses" if self.min_poses > 1 else ""
        )

    def why_not(self, problem: Problem) -> str:
        """Empty when the fault can occur in ``problem``, else why not (a clause)."""
        poses = problem.poses
        if poses.kind != self.variables:
            return (
                f"it is a mistake of {FAMILY[self.variables]} ({VARIABLE_WORDS[self.variables]}"
                f"), and {problem.name}'s variables are {VARIABLE_WORDS[poses.kind]}"
            )
        present = [f.kind for f in problem.factors if f.count > 0]
        if not set(self.factors) & set(present):
            return (
                f"it needs {_either(self.factors)} factors, and {problem.name} has "
                f"{', '.join(present) or 'no'} factors"
            )
        if poses.count < self.min_poses:
            return f"it needs >= {self.min_poses} poses, and {problem.name} has {poses.count}"
        return ""

    def applies_to(self, problem: Problem) -> bool:
        """Whether the fault can occur in ``problem`` (`why_not` is empty)."""
        return not self.why_not(problem)


FAULTS: dict[str, Fault] = {
    f.name: f
    for f in (
        Fault(
            "jacobian_sign",
            "sign error in one Jacobian entry",
            "the observation Jacobian's entry (0, 0) has the wrong sign: d(l-r)_x/dr_x = +1 "
            "(linear), d bearing/d r_x = -dy/q (bearing-range)",
            "position",
            ("landmark", "bearing_range"),
        ),
        Fault(
            "sigma_inverse",
            "Σ⁻¹ used instead of Σ^{-1/2}",
            "whitens every measurement with the information matrix Σ⁻¹ instead of its "
            "square root, so AᵀA holds Σ⁻² (the prior keeps its identity weight)",
            "position",
            ("displacement", "landmark", "bearing_range"),
        ),
        Fault(
            "correlation_ignored",
            "correlation of Σ ignored",
            "whitens with diag(1/σx, 1/σy), dropping the off-diagonal of Σ",
            "position",
            ("displacement", "landmark", "bearing_range"),
            shows_when="a covariance with non-zero correlation",
        ),
        Fault(
            "bearing_unwrapped",
            "bearing residual not wrapped",
            "uses z_bearing - h_bearing as is: a measured bearing stored below -π reads as "
            "an error of almost 2π",
            "position",
            ("bearing_range",),
            shows_when="a bearing residual beyond ±π (measured bearings not wrapped)",
        ),
        Fault(
            "landmark_off_by_one",
            "off-by-one landmark index",
            "looks landmarks up as landmarks[idx - 1], treating 0-based indices as 1-based; "
            "numpy's index -1 silently wraps landmark 0 to the last one",
            "position",
            ("landmark", "bearing_range"),
        ),
        Fault(
            "bearing_range_swapped",
            "bearing and range swapped",
            "predicts (range, bearing) with the Jacobian rows in that order, against "
            "measurements stored as (bearing, range)",
            "position",
            ("bearing_range",),
        ),
        Fault(
            "missing_prior",
            "missing prior",
            "never writes the prior rows A[0:2, 0:2] = I: the rows stay zero and the map's "
            "offset is undetermined (AᵀA singular)",
            "position",
            ("prior",),
        ),
        Fault(
            "odometry_reversed",
            "odometry measured t -> t-1",
            "predicts odometry as r_t - r_{t+1} (Jacobian [I, -I]) while the file stores "
            "r_{t+1} - r_t",
            "position",
            ("displacement",),
        ),
        Fault(
            "between_transposed",
            "transposed rotation in between",
            "computes pose j in the frame of pose i as R_i (t_j - t_i) instead of R_iᵀ (t_j - t_i)",
            "pose",
            ("relative_pose",),
            "residual and Jacobian",
        ),
        Fault(
            "heading_unwrapped",
            "heading residual not wrapped",
            "uses θ_j - θ_i - z_θ as is: a pair of headings on both sides of ±π reads as an "
            "error of almost 2π",
            "pose",
            ("relative_pose",),
            "residual e_θ",
            shows_when="a heading difference across ±π at the start",
        ),
        Fault(
            "jr_inverse_dropped",
            "relative-pose Jacobian without J_r⁻¹",
            "takes the derivative of logmap as the identity: ∂e/∂ξ_j = I and ∂e/∂ξ_i = "
            "-Ad(h⁻¹), dropping the heading coupling of J_r⁻¹(e)",
            "pose",
            ("relative_pose",),
            "∂e/∂θ",
        ),
        Fault(
            "landmark_xy_sign",
            "sign error in the landmark-xy Jacobian",
            "∂e_x/∂x_i of the landmark-in-robot-frame factor written +1 instead of -1",
            "pose",
            ("landmark_in_frame",),
            "∂e/∂x_i",
        ),
        Fault(
            "information_order",
            "information entries in TORO order",
            "reads the relative-pose information's upper triangle, stored in g2o's order "
            "(xx xy xθ yy yθ θθ), in TORO's (xx xy yy θθ xθ yθ); where that is not positive "
            "definite the whitening is undefined (NaN)",
            "pose",
            ("relative_pose",),
            "Ω",
        ),
        Fault(
            "gauge_wrong_pose",
            "gauge prior on the wrong pose",
            "holds pose 1 at its start instead of pose 0 (an id/index off-by-one)",
            "pose",
            ("prior",),
            "structure",
            min_poses=2,
        ),
    )
}
"""The catalogue, in display order: the course's faults, then the pose graphs'."""

assert tuple(FAULTS) == FAULT_NAMES
assert all(set(f.factors) <= set(DIAGNOSIS_KIND[f.variables]) for f in FAULTS.values())


def _either(kinds: tuple[str, ...]) -> str:
    """``a``, ``a or b``, ``a, b or c``."""
    return " or ".join([", ".join(kinds[:-1]), kinds[-1]] if len(kinds) > 1 else kinds)


def get_fault(name: str) -> Fault:
    """The catalogue entry ``name``; `UnknownFault` (one line, listing all) otherwise."""
    try:
        return FAULTS[name]
    except KeyError:
        raise UnknownFault(
            f"unknown fault {name!r}; choose one of {', '.join(FAULT_NAMES)} (--list-faults)"
        ) from None


def check_applies(fault: Fault, problem: Problem) -> None:
    """Raise `UsageError` (one line: the fault, the dataset, why) unless ``fault`` can occur
    in ``problem``."""
    why = fault.why_not(problem)
    if why:
        raise UsageError(f"fault {fault.name} does not apply to {problem.name}: {why}")


def catalogue_table() -> str:
    """The catalogue as a plain-text table (``slam-xcheck compare --list-faults``): each fault
    once, with where it applies and what the diagnosis must name."""
    from ..checks.criteria import format_table

    header = ("fault", "applies to", "diagnosis names", "mistake")
    rows = [
        (
            f.name,
            f.where(),
            ", ".join(f.factor_kinds) + (f" ({f.block})" if f.block else ""),
            f.mistake + (f" [shows only with {f.shows_when}]" if f.shows_when else ""),
        )
        for f in FAULTS.values()
    ]
    return "\n".join(format_table(header, rows, indent=""))
