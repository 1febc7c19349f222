"""Small helpers shared by the check modules: failed-call lines, number formatting."""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from native.schema.dataset import Dataset

from ..card import CheckLine
from ..diagnosis.removed_api import remarks
from ..sandbox.runner import CallOutcome


def fmt(value: float) -> str:
    """A figure for the card: ``3.1e-14``, ``0.25``, ``inf``."""
    if not np.isfinite(value):
        return str(value)
    if value == 0:
        return "0"
    if 1e-3 <= abs(value) < 1e4:
        return f"{value:.3g}"
    return f"{value:.2e}"


def call_failure(
    function: str, check: str, outcome: CallOutcome, dataset: str = "", what: str = ""
) -> CheckLine:
    """The failed line for a call that raised, timed out or crashed the worker."""
    where = f" at {outcome.where}" if outcome.where else ""
    item = f" (probe {outcome.item})" if outcome.item is not None else ""
    lead = f"{what}: " if what else ""
    diagnosis: list[str] = []
    stopped = stopped_line(outcome)
    if stopped:
        diagnosis.append(stopped)
    elif outcome.timed_out:
        diagnosis.append("the call did not return within the time limit (--timeout)")
    if outcome.error and "NameError" in outcome.error:
        diagnosis.append(
            "the function reaches for a name it does not define: run on its own (imported, "
            "not as a script) the variable does not exist"
        )
    diagnosis[:0] = remarks(outcome.error)
    diagnosis.extend(stand_in_remarks(outcome))
    return CheckLine(
        function,
        check,
        "fail",
        dataset,
        f"{lead}{outcome.error}{where}{item}",
        tuple(diagnosis),
        category="crash",
        caused_by=_culprit(function, outcome.where),
    )


DENSIFY = re.compile(r"\.(toarray|todense)\(|\.A\b|np\.(asarray|array)\([^)]*\bA\b")
"""A source line that turns a sparse matrix into a dense array."""


def stopped_line(outcome: CallOutcome) -> str | None:
    """For a call stopped by the time or memory limit at a known line (R5 of
    docs/homework-rules.md): ``over the memory limit at solvers.py:64 in solve_qr_colamd:
    `np.linalg.cond(A.toarray())` densifies a sparse matrix``; None otherwise."""
    error = outcome.error or ""
    memory = "memory limit" in error or "MemoryError" in error
    if not (outcome.timed_out or memory) or not outcome.where:
        return None
    limit = (
        "the time limit (--timeout)" if outcome.timed_out else "the memory limit (--memory-limit)"
    )
    source = outcome.extra.get("source")
    text = f"over {limit} at {outcome.where}"
    if source:
        text += f": `{source}`"
        if DENSIFY.search(source):
            text += (
                " densifies a sparse matrix (a dense copy of a SLAM-sized matrix: keep it sparse)"
            )
    return text


def _culprit(function: str, where: str | None) -> tuple[str, ...]:
    """The student function a failure happened in (``solvers.py:18 in solve_pinv`` ->
    ``solvers.solve_pinv``), when it is not ``function`` itself: the failure is then a
    consequence of that function's."""
    if not where or " in " not in where:
        return ()
    file, name = where.rsplit(" in ", 1)
    module = file.split(":", 1)[0].removesuffix(".py").replace("/", ".")
    culprit = f"{module}.{name}"
    return () if culprit == function or name.startswith("<") else (culprit,)


def stand_in_remarks(outcome: CallOutcome) -> list[str]:
    """Remarks when a call used a stand-in module (its result may then be meaningless)."""
    if not outcome.stand_ins_used:
        return []
    return [
        "the call used stand-in(s) for modules that are not installed: "
        + ", ".join(outcome.stand_ins_used)
    ]


def type_remarks(types: object, expected: Sequence[str]) -> list[str]:
    """Remarks on returned types that work but are unusual (a dense A, an np.matrix b)."""
    out = []
    got = types if isinstance(types, tuple) else (types,)
    for t, want in zip(got, expected, strict=False):
        if isinstance(t, str) and want and want not in t:
            out.append(f"returned {t} where the course returns {want}")
    return out


def first_failing(mask: np.ndarray) -> int | None:
    """Index of the first True, or None."""
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def linear_system_args(d: Dataset) -> tuple:
    """The course API's ``create_linear_system`` arguments for dataset ``d``: ``odoms``,
    ``observations``, ``sigma_odom``, ``sigma_observation`` (fresh writable copies),
    ``n_poses``, ``n_landmarks``."""
    return (
        np.array(d.odom),
        np.array(d.observations),
        np.array(d.sigma_odom),
        np.array(d.sigma_landmark),
        d.n_poses,
        d.n_landmarks,
    )
