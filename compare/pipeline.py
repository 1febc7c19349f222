"""The main job's orchestration: one dataset's comparison, with or without a fault.

`compare_dataset` runs the matrix of native solvers × GTSAM configurations
(`compare.checks.matrix.run_matrix`), or injects a fault (`compare.faults.inject`), and
diagnoses the outcome: a `DatasetComparison`, what ``slam-xcheck compare`` prints and
`compare.report` draws.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import slam_gtsam
from native.dataset import Dataset
from native.linear_system import PriorWeight
from native.linearization import linearize

from .checks.diagnostics import Diagnosis, KindCheck, diagnose, linearization_breakdown
from .checks.matrix import MatrixResult, run_matrix, start_point
from .faults import FaultReport, inject
from .tolerances import Tolerances


@dataclass(frozen=True)
class DatasetComparison:
    """One dataset's comparison: the verdicts, the diagnosis and what a fault did."""

    dataset: Dataset
    """The dataset."""
    matrix: MatrixResult
    """Every result and check."""
    diagnosis: Diagnosis
    """Where it disagrees, in words."""
    fault: FaultReport | None = None
    """With an injected fault: what it did (None otherwise)."""
    seconds: float = 0.0
    """Wall time of the comparison [s]."""
    notes: tuple[str, ...] = ()
    """Remarks about what was run (``pinv`` left out, a fault not applicable)."""
    prior: PriorWeight = "unit"
    """Prior weight both sides used."""

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form: the dataset's sizes, the matrix, the diagnosis, the fault status."""
        d = self.dataset
        return {
            "name": d.name,
            "path": None if d.path is None else str(d.path),
            "model": d.model,
            "n_poses": d.n_poses,
            "n_landmarks": d.n_landmarks,
            "n_observations": d.n_observations,
            "n_rows": d.n_rows,
            "n_cols": d.n_cols,
            "seconds": self.seconds,
            "notes": list(self.notes),
            "matrix": self.matrix.to_json_dict(),
            "diagnosis": self.diagnosis.to_json_dict(),
            "fault_status": None if self.fault is None else self.fault.status,
        }


def compare_dataset(
    dataset: Dataset,
    *,
    methods: Sequence[str] | None = None,
    configs: Sequence[slam_gtsam.GtsamConfig] | None = None,
    tol: Tolerances | None = None,
    fault: str | None = None,
    reference: str | None = None,
    prior: PriorWeight = "unit",
    marginal_variables: int | None = None,
    notes: Sequence[str] = (),
) -> DatasetComparison:
    """Run one dataset's matrix, or inject ``fault``, and diagnose the outcome.

    Parameters
    ----------
    dataset : Dataset
    methods, configs, reference, prior, marginal_variables
        As `compare.checks.matrix.run_matrix` (``reference`` is ignored with a fault: the faulty
        native side is always judged against the first GTSAM result).
    tol : Tolerances, optional
    fault : str, optional
        A `compare.faults.FAULTS` name. Where it does not apply, the unmodified code runs
        and a note says so.
    notes : sequence of str
        Remarks to carry into the report.

    Returns
    -------
    DatasetComparison
    """
    start = time.perf_counter()
    tol = Tolerances() if tol is None else tol
    notes = list(notes)
    fault_report = None
    if fault is not None:
        fault_report = inject(
            dataset,
            fault,
            methods,
            configs,
            tol,
            prior=prior,
            marginal_variables=marginal_variables,
        )
    if fault_report is not None and fault_report.matrix is not None:
        matrix = fault_report.matrix
        diagnosis = fault_report.diagnosis
        assert diagnosis is not None
    else:
        if fault_report is not None:
            notes.append(fault_report.headline() + "; ran the unmodified code")
        matrix = run_matrix(
            dataset,
            methods,
            configs,
            reference,
            tol,
            prior=prior,
            marginal_variables=marginal_variables,
        )
        kinds: tuple[KindCheck, ...] = ()
        if matrix.linearization is not None and not matrix.linearization.passed:
            x0 = start_point(dataset)
            A, b = linearize(dataset, x0, prior=prior)
            kinds = linearization_breakdown(dataset, x0, A, b, tol, prior=prior)
        diagnosis = diagnose(matrix, kinds)
    return DatasetComparison(
        dataset, matrix, diagnosis, fault_report, time.perf_counter() - start, tuple(notes), prior
    )
