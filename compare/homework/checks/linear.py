"""Checks of ``create_linear_system``: shape, prior, then every measurement's block vs GTSAM.

Used for ``linear.create_linear_system`` (at x = 0) and for
``nonlinear.create_linear_system(x, ...)`` (at the initial and at perturbed points): both
must return the course's ``(A, b)``, row order prior / odometry / observations.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from native.schema.dataset import Dataset, from_arrays

from ..card import CheckLine
from ..diagnosis.diagnose import Finding, diagnose
from ..diagnosis.equivalence import prior_verdict
from ..reference import Reference
from ..sandbox.runner import CallOutcome, Worker
from ..tolerances import BLOCK_RTOL
from .blocks import FactorTable, StudentRows, compare_factors, whole_system
from .common import (
    call_failure,
    first_failing,
    fmt,
    linear_system_args,
    stand_in_remarks,
    type_remarks,
)
from .isolation import tiny_dataset
from .script_globals import ScriptGlobals, mark

LINEAR_FUNCTION = "linear.create_linear_system"
KIND_TITLES = {"prior": "prior", "odometry": "odometry", "observation": "observation"}


@dataclass(frozen=True)
class SystemCheck:
    """What the block comparison of one returned system found (for the end-to-end checks)."""

    lines: tuple[CheckLine, ...]
    """The card lines."""
    usable: bool
    """The system had the right shape and could be cut into blocks."""


def system_lines(
    function: str,
    dataset: Dataset,
    table: FactorTable,
    outcome: CallOutcome,
    *,
    point: str = "",
    detailed: bool = True,
    ref_system: tuple[object, np.ndarray] | None = None,
    find_mistakes: bool = True,
) -> SystemCheck:
    """Card lines for one returned ``(A, b)`` against the reference ``table``.

    Parameters
    ----------
    function : str
        ``linear.create_linear_system`` or ``nonlinear.create_linear_system``.
    dataset : Dataset
    table : FactorTable
        GTSAM's blocks at the same point.
    outcome : CallOutcome
        The student's call.
    point : str
        Where the system was built (``at the initial state``), for the check names.
    detailed : bool
        One line each for shape, prior, odometry and observations (True), or a single
        line for all of it (False; the perturbed points).
    ref_system : (A, b), optional
        GTSAM's whole system, to tell a different row order from wrong blocks.
    find_mistakes : bool
        Match failing blocks against the candidate mistakes (False: verdicts and figures
        only, for a call judged again with reference callees, `checks.substitution`).
    """
    suffix = f" {point}" if point else ""
    name = dataset.name
    unusable = _unusable(function, outcome, suffix, name)
    if unusable is not None:
        return unusable
    A, b = outcome.value
    M, N = dataset.n_rows, dataset.n_cols
    shape_a = getattr(A, "shape", None)
    b_arr = np.asarray(b, dtype=float) if isinstance(b, np.ndarray) else None
    problems, remarks = _shape_problems(A, b_arr, outcome, M, N)
    lines: list[CheckLine] = []
    if detailed or problems:
        lines.append(
            CheckLine(
                function,
                f"shape of (A, b){suffix}",
                "fail" if problems else "pass",
                name,
                "; ".join(problems) if problems else f"A {M} x {N}, b ({M},), nnz(A) = {_nnz(A)}",
                tuple(_shape_diagnosis(problems, shape_a, dataset) + remarks),
                seconds=outcome.seconds,
                category="contract",
            )
        )
    can_cut = shape_a is not None and len(shape_a) == 2 and shape_a[1] == N and b_arr is not None
    if not can_cut:
        why = "not checkable: the number of columns differs from N"
        lines.append(CheckLine(function, f"blocks vs GTSAM{suffix}", "skip", name, why))
        return SystemCheck(tuple(lines), False)
    lines += _block_lines(
        function,
        dataset,
        table,
        StudentRows.from_system(A, b_arr, M),
        outcome,
        suffix=suffix,
        problems=bool(problems),
        detailed=detailed,
        ref_system=ref_system,
        find_mistakes=find_mistakes,
    )
    return SystemCheck(tuple(lines), not problems)


def _block_lines(
    function: str,
    dataset: Dataset,
    table: FactorTable,
    student: StudentRows,
    outcome: CallOutcome,
    *,
    suffix: str,
    problems: bool,
    detailed: bool,
    ref_system: tuple[object, np.ndarray] | None,
    find_mistakes: bool = True,
) -> list[CheckLine]:
    """The block comparison's lines: one per row kind (``detailed``) or one for all."""
    name = dataset.name
    lines: list[CheckLine] = []
    c, errors = compare_factors(student, table)
    failed = errors.failed
    prior_ok, prior_note = prior_verdict(table, c, dataset.sigma_odom)
    failed[0] = not prior_ok
    findings_by_kind = _findings(dataset, table, student, c, failed) if find_mistakes else {}
    order_note = _order_note(student, failed, ref_system)
    primary = {k for k, fs in findings_by_kind.items() if any(not _consequence(f) for f in fs)}
    if not detailed:
        lines.append(
            _summary_line(
                function,
                table,
                errors,
                failed,
                findings_by_kind,
                suffix,
                name,
                outcome,
                problems,
                order_note + (prior_note if not failed.any() else []),
            )
        )
    else:
        for kind in KINDS:
            mask = table.kind == kind
            if not mask.any():
                continue
            line = _kind_line(
                function,
                kind,
                table,
                errors,
                failed,
                mask,
                suffix,
                name,
                findings_by_kind.get(kind, []),
                prior_note if kind == "prior" else [],
                order_note,
            )
            lines.append(_consequence_of_others(line, function, kind, primary))
    return lines


def _consequence_of_others(line: CheckLine, function: str, kind: str, primary: set[str]):
    """Rows overwritten or left empty by another kind's misplaced rows: a consequence of
    that kind's mistake in the same function."""
    if line.failed and kind not in primary and primary - {kind}:
        return replace(line, caused_by=(function,))
    return line


def _unusable(function: str, outcome: CallOutcome, suffix: str, name: str) -> SystemCheck | None:
    """The lines of a call that crashed or returned no pair ``(A, b)``; None otherwise."""
    not_run = CheckLine(function, f"blocks vs GTSAM{suffix}", "skip", name, "no (A, b) to check")
    if not outcome.ok:
        return SystemCheck(
            (call_failure(function, f"builds (A, b){suffix}", outcome, name), not_run), False
        )
    value = outcome.value
    if isinstance(value, tuple) and len(value) == 2:
        return None
    wrong = CheckLine(
        function,
        f"returns (A, b){suffix}",
        "fail",
        name,
        f"returned {outcome.types!r}, expected a pair (A, b)",
        category="contract",
    )
    return SystemCheck((wrong, not_run), False)


KINDS = ("prior", "odometry", "observation")
"""The row kinds of a course system, in its row order."""


def _shape_problems(
    A: object, b_arr: np.ndarray | None, outcome: CallOutcome, M: int, N: int
) -> tuple[list[str], list[str]]:
    """``(problems, remarks)`` of a returned ``(A, b)``'s types and shapes: A sparse or
    dense (M, N), b (M,) or (M, 1) (the course's docstrings allow both; a remark)."""
    remarks = type_remarks(outcome.types, ("scipy.sparse", "numpy.ndarray"))
    remarks += stand_in_remarks(outcome)
    shape_a = getattr(A, "shape", None)
    problems = []
    if not (sp.issparse(A) or isinstance(A, np.ndarray)) or shape_a is None:
        problems.append(f"A is a {outcome.types[0]!s}, not a matrix")
    elif tuple(shape_a) != (M, N):
        problems.append(f"A is {shape_a[0]} x {shape_a[1]}, expected M x N = {M} x {N}")
    if b_arr is None:
        problems.append(f"b is a {outcome.types[1]!s}, not an array")
    elif b_arr.size != M or (b_arr.ndim == 2 and 1 not in b_arr.shape) or b_arr.ndim > 2:
        problems.append(f"b has shape {b_arr.shape}, expected ({M},)")
    elif b_arr.ndim == 2:
        remarks.append(f"b has shape {b_arr.shape}; the course's is ({M},)")
    return problems, remarks


MAX_DIAGNOSED = 2048
"""Failing blocks of one kind the diagnosis searches at most (evenly spread over them): the
hypotheses cost time per block, and a student's mistake is the same in every block it
touches (2d_linear has 52,566 observations; every project dataset fewer than this)."""


def _sampled(finding: Finding, kind: str, sample: int) -> str:
    """A finding's message with its count of blocks said to be of the ``sample``."""
    count = f"{finding.count} {kind} block(s)"
    return finding.message.replace(count, f"{finding.count} of {sample} sampled {kind} block(s)")


def _findings(
    dataset: Dataset, table: FactorTable, student: StudentRows, cut, failed: np.ndarray
) -> dict[str, list[Finding]]:
    """The diagnoses of each row kind's failing blocks, by kind."""
    out = {}
    for kind in KINDS:
        every = np.flatnonzero((table.kind == kind) & failed)
        ks = every
        if every.size > MAX_DIAGNOSED:  # evenly spread: a mistake of the function shows
            ks = np.unique(every[np.linspace(0, every.size - 1, MAX_DIAGNOSED).astype(int)])
        if ks.size:
            out[kind] = diagnose(
                table,
                student,
                ks,
                kind=kind,
                sigma_odom=dataset.sigma_odom,
                sigma_landmark=dataset.sigma_landmark,
                n_poses=dataset.n_poses,
                n_landmarks=dataset.n_landmarks,
                student_cut=cut,
            )
        if ks.size < every.size:
            note = f" (diagnosed on {ks.size} of the {every.size} failing {kind} blocks, spread)"
            out[kind] = [replace(f, message=_sampled(f, kind, ks.size) + note) for f in out[kind]]
    return out


def _order_note(
    student: StudentRows, failed: np.ndarray, ref_system: tuple[object, np.ndarray] | None
) -> list[str]:
    """A note when failing blocks are only a different row order of GTSAM's system."""
    if not failed.any() or ref_system is None:
        return []
    d_gram, d_grad = whole_system(student, *ref_system)
    if d_gram <= BLOCK_RTOL and d_grad <= BLOCK_RTOL:
        return [
            "the whole system's AᵀA and Aᵀb match GTSAM's: the rows are right but not "
            "in the course's order (prior, odometry, observations in file order)"
        ]
    return []


def _summary_line(
    function: str,
    table: FactorTable,
    errors,
    failed: np.ndarray,
    findings_by_kind: dict[str, list[Finding]],
    suffix: str,
    name: str,
    outcome: CallOutcome,
    problems: bool,
    notes: list[str],
) -> CheckLine:
    """One line for all of a system's blocks (the perturbed points)."""
    n_fail = int(failed.sum())
    worst = errors.worst if n_fail else max(errors.worst, 0.0)
    found = [f for kind in KINDS for f in findings_by_kind.get(kind, [])]
    diag = [f.message for f in sorted(found, key=_consequence)]
    first = first_failing(failed)
    detail = (
        f"{n_fail} of {table.n} blocks differ; first: {table.describe(first)}"
        if first is not None
        else f"{table.n} blocks (prior, {int((table.kind == 'odometry').sum())} odometry, "
        f"{int((table.kind == 'observation').sum())} observation), worst rel. error "
        f"{fmt(worst)}"
    )
    return CheckLine(
        function,
        f"blocks vs GTSAM{suffix}",
        "fail" if n_fail or problems else "pass",
        name,
        detail,
        tuple(diag + notes),
        seconds=outcome.seconds,
    )


CONSEQUENCE_FINDINGS = frozenset({"overwritten", "rows left zero", "structure"})
"""Findings that follow from another mistake (a misplaced measurement overwrites or
vacates rows) or are only evidence: never the root cause when another finding exists."""


def _consequence(finding: Finding) -> bool:
    return finding.name in CONSEQUENCE_FINDINGS


def _kind_line(
    function: str,
    kind: str,
    table: FactorTable,
    errors,
    failed: np.ndarray,
    mask: np.ndarray,
    suffix: str,
    name: str,
    findings,
    notes: Sequence[str],
    order_note: Sequence[str],
) -> CheckLine:
    n = int(mask.sum())
    bad = failed & mask
    n_bad = int(bad.sum())
    title = "prior rows 0–1" if kind == "prior" else f"{kind} blocks vs GTSAM"
    worst_gram = float(np.max(errors.gram[mask]))
    worst_grad = float(np.max(errors.grad[mask]))
    if n_bad:
        first = first_failing(bad)
        assert first is not None
        detail = (
            f"{n_bad} of {n} differ (worst AᵀA {fmt(worst_gram)}, Aᵀb {fmt(worst_grad)}); "
            f"first: {table.describe(first)}: AᵀA {fmt(float(errors.gram[first]))}, "
            f"Aᵀb {fmt(float(errors.grad[first]))}"
        )
        diagnosis = tuple([f.message for f in findings] + list(order_note))
    else:
        detail = f"{n} block(s), worst rel. error AᵢᵀAᵢ {fmt(worst_gram)}, Aᵢᵀbᵢ {fmt(worst_grad)}"
        diagnosis = tuple(notes)
    return CheckLine(function, title + suffix, "fail" if n_bad else "pass", name, detail, diagnosis)


def _shape_diagnosis(problems: list[str], shape_a, dataset: Dataset) -> list[str]:
    if not problems or shape_a is None or len(shape_a) != 2:
        return []
    M = dataset.n_rows
    rows, cols = shape_a
    out = []
    if rows == M - 2:
        out.append("2 rows short: the prior rows (0–1) are missing")
    elif rows == M - 2 * dataset.n_observations:
        out.append("the observation rows are missing")
    elif rows == 2 * dataset.n_odometry + 2 * dataset.n_observations:
        out.append("M computed without the prior: use M = 2 (n_odom + 1) + 2 n_obs")
    if cols == 2 * dataset.n_poses:
        out.append("N counts the poses only: use N = 2 (n_poses + n_landmarks)")
    elif cols == dataset.n_poses + dataset.n_landmarks:
        out.append("N counts variables, not coordinates: use N = 2 (n_poses + n_landmarks)")
    return out


def _nnz(A: object) -> int:
    if sp.issparse(A):
        return int(sp.csr_array(A).count_nonzero())
    return int(np.count_nonzero(A))


@dataclass(frozen=True)
class Built:
    """A student system kept in the worker for later checks."""

    stash: str
    """Its `runner.Stash` name."""
    supplied: tuple[str, ...]
    """Script globals supplied to build it (`script_globals`)."""
    restarts: int
    """`runner.Worker.restarts` when it was built (a restart loses it)."""


def check_linear_module(
    worker: Worker,
    references: Sequence[Reference],
    script: ScriptGlobals | None = None,
    built: dict[str, Built] | None = None,
) -> list[CheckLine]:
    """``linear.create_linear_system`` on every linear dataset; the system is kept in the
    worker (``keep='linear:<name>'``) and recorded in ``built`` for the end-to-end solves.
    With ``script``, a global that only the script defines is supplied (and reported there)
    when the call needs it."""
    lines: list[CheckLine] = []
    script = script or ScriptGlobals()
    for ref in references:
        d = ref.dataset
        outcome, supplied = script.call(
            worker,
            d,
            "linear",
            "create_linear_system",
            *linear_system_args(d),
            fresh=True,
            keep=f"linear:{d.name}",
        )
        result = system_lines(LINEAR_FUNCTION, d, ref.table, outcome, ref_system=ref.system)
        lines.extend(mark(result.lines, supplied))
        if outcome.ok and built is not None:
            built[d.name] = Built(f"linear:{d.name}", supplied, worker.restarts)
    return lines


COVERAGE_POINT = "on a landmark seen once and a pose with no observation"


def coverage_dataset(model: str) -> Dataset:
    """A small dataset (sizes no course file has) in which landmark 2 is seen once and pose
    4 observes nothing: rows and columns that every course file fills densely."""
    d = tiny_dataset(model, 6, 3, 21)
    obs = np.asarray(d.observations)
    pose, landmark = obs[:, 0].astype(int), obs[:, 1].astype(int)
    keep = (pose != 4) & ((landmark != 2) | (pose == 1))
    arrays = dict(d.to_npz_dict())
    arrays["observations"] = obs[keep]
    return from_arrays(arrays, model, name=f"coverage_{model}")


def check_coverage(
    worker: Worker, model: str, script: ScriptGlobals | None = None
) -> list[CheckLine]:
    """``create_linear_system`` of ``linear.py`` (``model='linear'``) or ``nonlinear.py``
    on `coverage_dataset`, against GTSAM's blocks (one line; ``script``: see
    `script_globals`)."""
    d = coverage_dataset(model)
    ref = Reference.of(d)
    if model == "linear":
        module, args = "linear", linear_system_args(d)
    else:
        module, args = "nonlinear", (np.array(ref.initial), *linear_system_args(d))
    outcome, supplied = (script or ScriptGlobals()).call(
        worker, d, module, "create_linear_system", *args, fresh=True
    )
    function = f"{module}.create_linear_system"
    result = system_lines(function, d, ref.table, outcome, point=COVERAGE_POINT, detailed=False)
    return mark(result.lines, supplied)
