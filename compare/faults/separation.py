"""How far each fault lands from the reference, in the agreement rule's own units: the
separation table of ``slam-xcheck compare --list-faults --separation DATA...``.

For every fault of the catalogue on every dataset it applies to, the faulty native side
(`compare.faults.injection.solve_with_fault` for the course, `compare.faults.pose_graph
.faulty_side` for pose graphs) runs from the common start and its estimate ``a`` is judged
against GTSAM's ``b`` by the rule (`compare.checks.agreement.Judge`, in the dataset's exact
cost, `compare.problem`). The figure is the largest judged ratio::

    ratio = max over the rows optimality, separation, reported cost of  value / tolerance
            optimality     λ_a / τ_a                     the faulty estimate is not the optimum
            separation     ||A_b (a ⊖ b)|| / (λ_a + λ_b + τ_b)
            reported cost  |chi2 a side reports - the problem's| / (2 eps)

``ratio > 1`` is the estimate disagreeing: the fault is caught by the estimate, and the
ratio says by how much (100 means the fault's effect is 100 times what the arithmetic can
resolve). The per-factor linearization check at the start (`compare.checks.linearization`,
`compare.checks.pose_graph_linearization`) is run too and its largest ratio shown: a fault
whose estimate agrees can still be caught there (a Jacobian error that leaves the optimum
where it is). A faulty run that fails (a singular system) has a NaN estimate: its ratio is
infinite (a NaN fails every row) and the failure is named.

Each dataset also gets one row without a fault (``(no fault)``: native's own pipeline, the
same solver, judged the same way): its ratio is at most 1 where the two backends agree, so
a fault's ratio is the fault's, not the pipeline's. Where it is not (both Gauss-Newton runs
diverge), the estimates measure no fault: those rows count as caught only by the
linearization check, and say so.

Nothing here is a tolerance of its own: every denominator is the rule's
(`compare.checks.optimality`), every linearization bound the per-factor rounding bound
(`compare.checks.factor_linearization`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from native.course.linear_system import PriorWeight
from native.pose_graph.initialization import initial_values
from native.schema.dataset import Dataset
from native.schema.pose_graph import PoseGraph

from ..checks.agreement import Agreement, Criterion, Judge, format_table, json_float
from ..problem import Problem, course_problem, pose_graph_problem
from ..tolerances import Tolerances
from .catalogue import FAULTS, Fault

RULE_ROWS = ("optimality", "separation", "reported cost")
"""The judged rows of `compare.checks.agreement` the figure is taken from (the reference's
own optimality says nothing about the fault)."""

COURSE_METHOD = "qr_colamd"
"""Native solver of the course's faulty runs: QR on ``A``, rank-revealing, so that a fault
that makes ``AᵀA`` singular (``missing_prior``) still has an estimate to judge."""
POSE_GRAPH_METHOD = "cholmod"
"""Native solver of the pose graphs' faulty runs (`compare`'s default)."""
NO_FAULT = "(no fault)"
"""The name of a dataset's row without a fault."""


def ratio(criterion: Criterion) -> float:
    """``value / tolerance`` of a judged row; NaN (a failed figure) counts as infinite, and a
    zero tolerance gives 0 for a zero value, infinity otherwise."""
    value, tol = criterion.value, criterion.tolerance
    if math.isnan(value):
        return math.inf
    if tol <= 0.0 or math.isnan(tol):
        return 0.0 if value == 0.0 else math.inf
    return value / tol


def worst_ratio(
    criteria: Iterable[Criterion], names: Sequence[str] | None = None
) -> tuple[float, str]:
    """The largest `ratio` over the judged ``criteria`` (those named ``names``), and its
    row's name (``optimality (NaN)`` for a figure that could not be computed); ``(nan, "")``
    when there is none."""
    rows = [c for c in criteria if c.judged and (names is None or c.name in names)]
    if not rows:
        return math.nan, ""
    worst = max(rows, key=ratio)  # the first of equals: a NaN estimate names its first row
    return ratio(worst), worst.name + (" (NaN)" if math.isnan(worst.value) else "")


@dataclass(frozen=True, eq=False)
class SeparationRow:
    """One (fault, dataset) of the table."""

    fault: Fault | None
    """The fault; None for the dataset's row without a fault (native's own pipeline)."""
    dataset: str
    """Dataset or file name."""
    problem: str = ""
    """`Problem.summary` of what was judged."""
    reason: str = ""
    """Why the fault does not apply (`Fault.why_not`); "" when it does."""
    agreement: Agreement | None = None
    """The faulty estimate against GTSAM's; None when not applicable."""
    linearization: Any = None
    """The per-factor linearization check at the start (a `Check` with ``criteria`` and
    ``passed``); None when not applicable."""
    method: str = ""
    """Native linear solver of the faulty run."""
    notes: tuple[str, ...] = ()
    """The faulty run's failure, if it failed."""
    seconds: float = 0.0
    baseline_agrees: bool = True
    """The dataset's row without a fault agrees: False where native's own pipeline already
    disagrees with GTSAM (both diverged), so that an estimate's ratio measures no fault."""

    @property
    def name(self) -> str:
        """The fault's name, ``(no fault)`` for native's own pipeline."""
        return NO_FAULT if self.fault is None else self.fault.name

    @property
    def applicable(self) -> bool:
        """The fault can occur in this dataset."""
        return not self.reason

    @property
    def estimate(self) -> tuple[float, str]:
        """``(ratio, row)``: the largest judged ratio over `RULE_ROWS`."""
        if self.agreement is None:
            return math.nan, ""
        return worst_ratio(self.agreement.criteria, RULE_ROWS)

    @property
    def linearization_ratio(self) -> tuple[float, str]:
        """``(ratio, criterion)`` of the linearization check (difference / its rounding bound)."""
        if self.linearization is None:
            return math.nan, ""
        return worst_ratio(self.linearization.criteria)

    @property
    def caught_by(self) -> str:
        """``estimate and linearization``, ``estimate only``, ``linearization only``,
        ``not caught`` or ``not applicable``."""
        if not self.applicable:
            return "not applicable"
        if self.fault is None:
            return "agrees" if self.estimate[0] <= 1.0 else "DISAGREES without a fault"
        by_estimate = self.estimate[0] > 1.0 and self.baseline_agrees
        by_linearization = self.linearization is not None and not self.linearization.passed
        if by_estimate:
            return "estimate and linearization" if by_linearization else "estimate only"
        return "linearization only" if by_linearization else "not caught"

    @property
    def caught(self) -> bool:
        """A fault some check catches: by the estimate or by the linearization."""
        return self.fault is not None and self.caught_by.startswith(("estimate", "linearization"))

    def cells(self) -> tuple[str, ...]:
        """The row of `separation_table`."""
        if not self.applicable:
            return (self.name, self.dataset, *("-",) * 7, f"not applicable: {self.reason}")
        assert self.agreement is not None
        value, row = self.estimate
        lin, lin_row = self.linearization_ratio
        oa = self.agreement.optimality_a
        why = self.caught_by + "".join(f"; {n}" for n in self.notes)
        if self.caught_by == "not caught" and self.fault is not None and self.fault.shows_when:
            why += f" (shows only with {self.fault.shows_when})"
        if self.fault is not None and not self.baseline_agrees:
            why += "; the estimate measures no fault here: without one it disagrees too"
        return (
            self.name,
            self.dataset,
            f"{value:.1e}",
            row,
            f"{oa.decrement:.1e}",
            f"{oa.resolution:.1e}",
            f"{self.agreement.separation:.1e}",
            f"{lin:.1e}",
            lin_row,
            why,
        )

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form: the ratios, the rows they come from, λ, τ, the full agreement."""
        out: dict[str, Any] = {
            "fault": self.fault and self.fault.name,
            "dataset": self.dataset,
            "applicable": self.applicable,
            "reason": self.reason,
            "caught_by": self.caught_by,
            "baseline_agrees": self.baseline_agrees,
        }
        if self.agreement is None:
            return out
        value, row = self.estimate
        lin, lin_row = self.linearization_ratio
        oa = self.agreement.optimality_a
        return {
            **out,
            "problem": self.problem,
            "method": self.method,
            "ratio": json_float(value),
            "ratio_row": row,
            "decrement": json_float(oa.decrement),
            "resolution": json_float(oa.resolution),
            "separation": json_float(self.agreement.separation),
            "linearization_ratio": json_float(lin),
            "linearization_row": lin_row,
            "notes": list(self.notes),
            "seconds": self.seconds,
            "agreement": self.agreement.to_json_dict(),
        }


HEADER = (
    "fault",
    "dataset",
    "ratio",
    "row",
    "λ",
    "τ",
    "s",
    "lin ratio",
    "lin row",
    "caught by",
)


def separation_table(rows: Sequence[SeparationRow]) -> str:
    """The table, fault by fault in catalogue order, each on every dataset in the order given;
    ``ratio`` is the estimate's (row: which rule row gives it), ``λ``/``τ`` the faulty
    estimate's decrement and resolution [σ], ``s`` its separation from GTSAM's [σ], ``lin
    ratio`` the linearization check's."""
    order = {name: k for k, name in enumerate((NO_FAULT, *FAULTS))}
    datasets = {r.dataset: k for k, r in reversed(list(enumerate(rows)))}
    ordered = sorted(rows, key=lambda r: (order[r.name], datasets[r.dataset]))
    return "\n".join(format_table(HEADER, [r.cells() for r in ordered], indent=""))


def _failure_notes(result: Any) -> tuple[str, ...]:
    return tuple(n for n in getattr(result, "notes", ()) if str(n).startswith("failed"))


Side = Callable[[Fault | None], tuple[Any, Any]]
"""``fault -> (estimate, linearization check)``: one dataset's faulty run (None: native's own)
from the common start, and its per-factor linearization check there."""


def _rows(
    problem: Problem,
    faults: Iterable[Fault] | None,
    reference: Callable[[], Any],
    side: Side,
    method: str,
    progress: Callable[[str], None] | None,
) -> list[SeparationRow]:
    """Every fault's row on one problem (and the row without a fault), each judged against
    ``reference()`` (solved once, only when some fault applies) by one `Judge`."""
    rows: list[SeparationRow] = []
    applicable: list[Fault | None] = [None]
    for f in FAULTS.values() if faults is None else faults:
        why = f.why_not(problem)
        if why:
            rows.append(SeparationRow(f, problem.name, problem.summary(), reason=why))
        else:
            applicable.append(f)
    if len(applicable) == 1:
        return rows
    judge = Judge(problem)
    b = reference()
    measured: list[SeparationRow] = []
    for fault in applicable:
        if progress is not None:
            progress(f"{problem.name}: {NO_FAULT if fault is None else fault.name} ...")
        t = time.perf_counter()
        a, lin = side(fault)
        measured.append(
            SeparationRow(
                fault,
                problem.name,
                problem.summary(),
                agreement=judge.agree(a, b),
                linearization=lin,
                method=method,
                notes=_failure_notes(a),
                seconds=time.perf_counter() - t,
            )
        )
    agrees = measured[0].caught_by == "agrees"  # the row without a fault, run first
    return rows + [replace(r, baseline_agrees=agrees) for r in measured]


def course_separation(
    dataset: Dataset,
    faults: Iterable[Fault] | None = None,
    *,
    method: str = COURSE_METHOD,
    prior: PriorWeight = "unit",
    tol: Tolerances | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[SeparationRow]:
    """The separation rows of a course dataset: every fault of ``faults`` (default: the
    catalogue) and none, each native run judged against GTSAM's default configuration, both
    from `compare.checks.matrix.start_point`."""
    import slam_gtsam
    from slam_gtsam import GtsamConfig

    from ..checks.linearization import compare_linearization, rhs_rounding
    from ..checks.matrix import start_point
    from .injection import solve_with_fault
    from .linearization import faulty_linearize

    tol = Tolerances() if tol is None else tol
    x0 = start_point(dataset)
    initial = None if dataset.model == "linear" else x0
    blocks: list[Any] = []
    rounding = rhs_rounding(dataset, prior)

    def reference() -> Any:
        blocks.append(slam_gtsam.linearize_factors(dataset, x0, prior=prior))
        return slam_gtsam.solve(dataset, replace(GtsamConfig(), prior=prior), initial=x0)

    def side(fault: Fault | None) -> tuple[Any, Any]:
        run = solve_with_fault(dataset, fault, method, prior=prior, initial=initial)
        A, b = faulty_linearize(fault, dataset, x0, prior=prior)
        return run, compare_linearization(A, b, blocks[0], tol, rounding=rounding, state=x0)

    problem = course_problem(dataset, prior)
    return _rows(problem, faults, reference, side, method, progress)


def pose_graph_separation(
    graph: PoseGraph,
    faults: Iterable[Fault] | None = None,
    *,
    method: str = POSE_GRAPH_METHOD,
    tol: Tolerances | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[SeparationRow]:
    """The separation rows of a pose graph: every fault of ``faults`` (default: the
    catalogue) and none, each native Gauss-Newton judged against GTSAM's Gauss-Newton, both
    from the common start (`initial_values`), in GTSAM's convention with the exact
    derivative (`compare.problem.pose_graph_problem`)."""
    from slam_gtsam.pose_graph import PoseGraphGtsamConfig, solve_pose_graph_gtsam

    from ..checks.pose_graph_depth import linearization_check, native_pose_graph_side
    from .pose_graph import faulty_side

    tol = Tolerances() if tol is None else tol
    start = initial_values(graph)

    def reference() -> Any:
        return solve_pose_graph_gtsam(graph, PoseGraphGtsamConfig(), initial=start)

    def side(fault: Fault | None) -> tuple[Any, Any]:
        run = native_pose_graph_side(graph, start) if fault is None else faulty_side(fault, graph)
        return run.solve(method, start), linearization_check(graph, run, start, tol)

    problem = pose_graph_problem(graph, start[0])
    return _rows(problem, faults, reference, side, method, progress)


def separation_json(rows: Sequence[SeparationRow]) -> dict[str, Any]:
    """The ``--json`` part of a separation run: ``separation`` (one entry per row),
    ``all_caught`` (every applicable fault is caught by some check) and ``baseline_agrees``
    (every row without a fault agrees)."""
    return {
        "all_caught": all(r.caught for r in rows if r.applicable and r.fault is not None),
        "baseline_agrees": all(r.caught_by == "agrees" for r in rows if r.fault is None),
        "separation": [r.to_json_dict() for r in rows],
    }


def separation_summary(rows: Sequence[SeparationRow]) -> str:
    """The line under the table: how many pairs apply, how many are caught, which datasets
    already disagree without a fault, and what the columns mean."""
    faulty = [r for r in rows if r.fault is not None]
    applicable = [r for r in faulty if r.applicable]
    caught = sum(r.caught for r in applicable)
    baseline = [r.dataset for r in rows if r.fault is None and r.caught_by != "agrees"]
    return (
        f"{len(applicable)} applicable (fault, dataset) pair(s): {caught} caught, "
        f"{len(applicable) - caught} not; {len(faulty) - len(applicable)} not applicable; "
        + (f"without a fault {', '.join(baseline)} already disagree(s). " if baseline else "")
        + "ratio: the largest judged value/tolerance of the rule's optimality, separation and "
        "reported cost rows (> 1: the estimate disagrees); lin ratio: the per-factor "
        "linearization check's largest value/tolerance"
    )
