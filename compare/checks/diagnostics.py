"""Turning failed checks into a diagnosis: which factor type, which aspect, which solver.

The checks of `compare.checks.matrix` say *that* two sides differ; this module says *where*, in
the order a person debugging an implementation would look::

    1. factors      the linearization at the common start point, split by factor type
                    (prior, odometry, landmark): which types differ, the first factor of
                    each, and which aspect of it
                        information AᵢᵀAᵢ differs       the Jacobian or the noise weights
                        only gradient Aᵢᵀbᵢ differs      the residual z - h(x): measurement
                                                        function, sign convention, wrapping
                        entries outside the columns     the factor acts on the wrong
                                                        variables (an index error)
    2. iterations   bearing-range: the first iteration where the costs part
    3. estimates    which criteria fail (shape, offset, cost) and for which results; when
                    every factor agrees, the difference is in the solve, and the results
                    that fail name the solver

The one-line summary reads like ``odometry factors differ (first: odometry 0, poses
0→1) — the prior and landmark factors agree``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse

import slam_gtsam
from native.schema.dataset import FACTOR_KINDS, Dataset

from ..tolerances import Tolerances
from .agreement import Agreement, Criterion
from .linearization import FactorMismatch, LinearizationCheck, compare_linearization, rhs_rounding
from .matrix import MatrixResult

ASPECT_MEANING: dict[str, str] = {
    "information AᵢᵀAᵢ": "the Jacobian or the noise weights (whitening)",
    "gradient Aᵢᵀbᵢ": "the residual z - h(x): measurement function, sign convention or "
    "angle wrapping",
    "structure": "the factor acts on the wrong variables (an index error)",
}
"""What a failing per-factor criterion points at (criterion names of
`compare.checks.linearization.compare_linearization`)."""


@dataclass(frozen=True)
class KindCheck:
    """The linearization check restricted to the factors of one type."""

    kind: str
    """``prior``, ``odometry`` or ``landmark``."""
    n_factors: int
    """Factors of this type."""
    check: LinearizationCheck
    """`compare.checks.linearization.compare_linearization` over these factors only."""

    @property
    def passed(self) -> bool:
        """True when every factor of this type agrees."""
        return self.check.passed

    @property
    def n_mismatched(self) -> int:
        """Factors of this type beyond tolerance."""
        return self.check.n_mismatched

    @property
    def first(self) -> FactorMismatch | None:
        """The first factor of this type beyond tolerance, None when all agree."""
        return self.check.mismatches[0] if self.check.mismatches else None

    @property
    def failed_aspects(self) -> tuple[str, ...]:
        """Names of the failing per-factor criteria (information, gradient, structure)."""
        return tuple(c.name for c in self.check.failed)

    def explanation(self) -> str:
        """What the failing aspects point at, one phrase; empty when the type agrees."""
        aspects = self.failed_aspects
        if not aspects:
            return ""
        if "structure" in aspects:
            return ASPECT_MEANING["structure"]
        if "information AᵢᵀAᵢ" in aspects:
            return ASPECT_MEANING["information AᵢᵀAᵢ"]
        if "gradient Aᵢᵀbᵢ" in aspects:
            return "information AᵢᵀAᵢ agrees, so " + ASPECT_MEANING["gradient Aᵢᵀbᵢ"]
        return ", ".join(aspects)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "kind": self.kind,
            "n_factors": self.n_factors,
            "n_mismatched": self.n_mismatched,
            "passed": self.passed,
            "failed_aspects": list(self.failed_aspects),
            "explanation": self.explanation(),
            "first": None if self.first is None else self.first.to_json_dict(),
        }


def linearization_by_kind(
    A: scipy.sparse.sparray,
    b: np.ndarray,
    reference: slam_gtsam.FactorBlocks,
    tol: Tolerances | None = None,
    *,
    max_listed: int = 3,
    rounding: np.ndarray | None = None,
) -> tuple[KindCheck, ...]:
    """`compare_linearization` per factor type, in `FACTOR_KINDS` order.

    Parameters
    ----------
    A : scipy sparse array, shape (M, N)
        First side's whitened Jacobian (native), rows in measurement order.
    b : ndarray, shape (M,)
    reference : slam_gtsam.FactorBlocks
        GTSAM's linearization at the same point.
    tol : Tolerances, optional
    max_listed : int
        Mismatching factors kept per type.
    rounding : ndarray, shape (n_factors,), optional
        As `compare_linearization` (`rhs_rounding` of the dataset).

    Returns
    -------
    tuple of KindCheck
        One per type that has factors.
    """
    tol = Tolerances() if tol is None else tol
    A = scipy.sparse.csr_array(A)
    b = np.asarray(b, dtype=float)
    kinds = np.asarray(reference.kind).astype(str)
    if A.shape[0] != 2 * kinds.size:  # rows cannot be matched: one whole-system verdict
        whole = compare_linearization(A, b, reference, tol, rounding=None)
        return (KindCheck("all", kinds.size, whole),)
    out = []
    for kind in FACTOR_KINDS:
        factors = np.flatnonzero(kinds == kind)
        if factors.size == 0:
            continue
        rows = (2 * factors[:, None] + np.arange(2)[None, :]).ravel()
        subset = slam_gtsam.FactorBlocks(
            kind=reference.kind[factors],
            index=reference.index[factors],
            pose_id=reference.pose_id[factors],
            other_id=reference.other_id[factors],
            columns=reference.columns[factors],
            jacobians=reference.jacobians[factors],
            rhs=reference.rhs[factors],
        )
        check = compare_linearization(
            A[rows],
            b[rows],
            subset,
            tol,
            max_listed=max_listed,
            rounding=None if rounding is None else np.asarray(rounding)[factors],
        )
        out.append(KindCheck(kind, int(factors.size), check))
    return tuple(out)


def linearization_breakdown(
    dataset: Dataset,
    x: np.ndarray,
    A: scipy.sparse.sparray,
    b: np.ndarray,
    tol: Tolerances | None = None,
    *,
    prior: str = "unit",
) -> tuple[KindCheck, ...]:
    """`linearization_by_kind` of native's ``A, b`` at ``x`` against GTSAM's at ``x``."""
    reference = slam_gtsam.linearize_factors(dataset, x, prior=prior)  # type: ignore[arg-type]
    rounding = rhs_rounding(dataset, prior)  # type: ignore[arg-type]
    return linearization_by_kind(A, b, reference, tol, rounding=rounding)


@dataclass(frozen=True)
class Diagnosis:
    """Where two sides differ, in words, with the figures behind them."""

    dataset: str
    """Dataset name."""
    passed: bool
    """True when every check of the matrix passed (nothing to diagnose)."""
    differing_kinds: tuple[str, ...]
    """Factor types whose linearization differs, in measurement order."""
    agreeing_kinds: tuple[str, ...]
    """Factor types that agree."""
    summary: str
    """One line: the factor types that differ (first factor of each) and those that agree,
    or where the difference arises when every factor agrees."""
    details: tuple[str, ...]
    """Further lines: per-type aspect, first divergent iteration, failing estimates."""
    first_divergence: int | None
    """Earliest iteration where a native and a GTSAM run part (bearing-range), else None."""
    failing_results: tuple[str, ...]
    """Labels of results that disagree with the reference."""
    kinds: tuple[KindCheck, ...] = ()
    """The per-type linearization checks behind `differing_kinds`."""

    def pretty_str(self) -> str:
        """The summary, then the details indented."""
        return "\n".join([f"diagnosis: {self.summary}", *(f"  {d}" for d in self.details)])

    def __str__(self) -> str:
        return self.pretty_str()

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "dataset": self.dataset,
            "passed": self.passed,
            "differing_kinds": list(self.differing_kinds),
            "agreeing_kinds": list(self.agreeing_kinds),
            "summary": self.summary,
            "details": list(self.details),
            "first_divergence": self.first_divergence,
            "failing_results": list(self.failing_results),
            "kinds": [k.to_json_dict() for k in self.kinds],
        }


def diagnose(matrix: MatrixResult, kinds: Sequence[KindCheck] | None = None) -> Diagnosis:
    """Diagnose a `MatrixResult`.

    Parameters
    ----------
    matrix : MatrixResult
        From `compare.checks.matrix.run_matrix`, or `compare.faults.inject`
        (``FaultReport.matrix``).
    kinds : sequence of KindCheck, optional
        The linearization split by factor type (`linearization_by_kind`); without it the
        factor types come from ``matrix.linearization``'s counts and its first mismatch.

    Returns
    -------
    Diagnosis
    """
    kinds = tuple(kinds or ())
    differing, agreeing, firsts = _factor_verdict(matrix.linearization, kinds)
    failing = tuple(a for a in matrix.versus_reference if not a.passed)
    failing_labels = tuple(a.a_label for a in failing)
    divergences = [c.first_divergence for c in matrix.iterations if not c.passed]
    first_divergence = min((d for d in divergences if d is not None), default=None)

    details: list[str] = []
    for k in kinds:
        if not k.passed and k.first is not None:
            aspects = ", ".join(k.failed_aspects)
            details.append(
                f"{k.kind}: {k.n_mismatched} of {k.n_factors} factors differ ({aspects}) — "
                f"{k.explanation()}"
            )
    if first_divergence is not None:
        where = (
            "at the start point" if first_divergence == 0 else f"at iteration {first_divergence}"
        )
        details.append(
            f"iterations: native and GTSAM costs part {where}"
            + (" (the cost functions differ)" if first_divergence == 0 else "")
        )
    details += _estimate_lines(matrix, failing)
    if matrix.marginals is not None and not matrix.marginals.passed:
        details.append(f"marginals: {matrix.marginals.pretty_str().splitlines()[0]}")

    summary = _summary(matrix, differing, agreeing, firsts, failing)
    return Diagnosis(
        dataset=matrix.dataset,
        passed=matrix.passed,
        differing_kinds=differing,
        agreeing_kinds=agreeing,
        summary=summary,
        details=tuple(details),
        first_divergence=first_divergence,
        failing_results=failing_labels,
        kinds=kinds,
    )


def _summary(
    matrix: MatrixResult,
    differing: tuple[str, ...],
    agreeing: tuple[str, ...],
    firsts: dict[str, FactorMismatch],
    failing: Sequence[Agreement],
) -> str:
    """`Diagnosis.summary`: the differing factor types, else where the difference arises."""
    if matrix.passed:
        return "everything agrees — " + (
            "every factor type agrees at the start point"
            if matrix.linearization is not None
            else "estimates and costs agree"
        )
    if differing:
        shown = "; ".join(_first_name(firsts[k]) for k in differing if k in firsts)
        summary = f"{_kinds_phrase(differing)} differ" + (f" (first: {shown})" if shown else "")
        if agreeing:
            summary += f" — the {_kinds_phrase(agreeing)} agree"
        return summary
    if matrix.linearization is not None and not matrix.linearization.passed:
        return "the linearizations cannot be matched factor by factor: " + "; ".join(
            f"{c.name}: {c.detail}" for c in matrix.linearization.failed
        )
    if matrix.linearization is not None and failing:
        return (
            "every factor agrees at the start point, so the difference arises in the solve: "
            + _solver_phrase(matrix, failing)
        )
    if failing:
        return "the estimates differ: " + _solver_phrase(matrix, failing)
    failed = [c for c in matrix.checks if not c.passed]
    return f"{len(failed)} check(s) disagree: " + "; ".join(
        c.pretty_str().splitlines()[0] for c in failed[:3]
    )


def _factor_verdict(
    linearization: LinearizationCheck | None, kinds: tuple[KindCheck, ...]
) -> tuple[tuple[str, ...], tuple[str, ...], dict[str, FactorMismatch]]:
    """(differing types, agreeing types, first mismatch of each differing type)."""
    if kinds and kinds[0].kind != "all":
        differing = tuple(k.kind for k in kinds if not k.passed)
        agreeing = tuple(k.kind for k in kinds if k.passed)
        firsts = {k.kind: k.first for k in kinds if k.first is not None}
        return differing, agreeing, firsts
    if linearization is None:
        return (), (), {}
    counts = linearization.mismatched_by_kind
    differing = tuple(k for k in FACTOR_KINDS if counts.get(k, 0))
    agreeing = tuple(k for k in FACTOR_KINDS if k in counts and not counts[k])
    firsts: dict[str, FactorMismatch] = {}
    for m in linearization.mismatches:
        firsts.setdefault(m.kind, m)
    return differing, agreeing, firsts


def _first_name(m: FactorMismatch) -> str:
    """``odometry 0, poses 0→1``, ``observation 17, pose 3 → landmark 5``, ``prior on pose 0``."""
    if m.kind == "odometry":
        return f"odometry {m.index}, poses {m.pose_id}→{m.other_id}"
    if m.kind == "landmark":
        return f"observation {m.index}, pose {m.pose_id} → landmark {m.other_id}"
    return "prior on pose 0"


def _kinds_phrase(kinds: Sequence[str]) -> str:
    """``odometry factors``, ``prior and landmark factors``, ``prior, odometry and landmark
    factors``."""
    names = list(kinds)
    text = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
    return f"{text} factors"


def _solver_phrase(matrix: MatrixResult, failing: Sequence[Agreement]) -> str:
    """Which results fail against the reference, and whether that is every native one."""
    natives = [r.label for r in matrix.results if r.backend == "native"]
    bad_native = [a.a_label for a in failing if a.a_label in natives]
    bad_other = [a.a_label for a in failing if a.a_label not in natives]
    parts = []
    if bad_native and len(bad_native) == len(natives) and len(natives) > 1:
        parts.append(f"every native solver ({len(natives)}) disagrees with {matrix.reference}")
    elif bad_native:
        parts.append(
            f"{', '.join(bad_native)} disagree(s) with {matrix.reference} while "
            f"{len(natives) - len(bad_native)} other native solver(s) agree"
        )
    if bad_other:
        parts.append(f"{', '.join(bad_other)} disagree(s) with {matrix.reference}")
    return "; ".join(parts)


def _estimate_lines(matrix: MatrixResult, failing: Sequence[Agreement]) -> list[str]:
    """One line per distinct failure pattern of the results against the reference."""
    if not failing:
        return []
    first = failing[0]
    failed: tuple[Criterion, ...] = first.failed
    names = ", ".join(c.name for c in failed)
    lines = [
        f"estimates: {len(failing)} of {len(matrix.versus_reference)} results disagree with "
        f"{matrix.reference}; {first.a_label} fails {names}"
    ]
    for c in failed:
        unit = f" {c.unit}" if c.unit else ""
        lines.append(f"  {c.name}: {c.value:.3g}{unit} > {c.tolerance:.3g}{unit} ({c.detail})")
    notes = [n for r in matrix.results if r.label == first.a_label for n in r.notes]
    lines += [f"  note: {n}" for n in notes if not n.startswith("fault injected")]
    return lines
