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

import numpy as np

import slam_gtsam
from native.course.bearing_range import ZeroRangeError
from native.course.linear_system import PriorWeight
from native.course.linearization import linearize
from native.schema.dataset import Dataset
from native.solvers.conditioning import condition_number, digits_kept
from native.solvers.gauss_newton import GaussNewtonConfig

from .checks.diagnostics import Diagnosis, KindCheck, diagnose, linearization_breakdown
from .checks.matrix import MatrixResult, run_matrix, start_point
from .errors import NumericalFailure, about
from .faults import FaultReport, inject
from .tolerances import Tolerances

NUMERICAL_ERRORS: tuple[type[BaseException], ...] = (
    np.linalg.LinAlgError,  # a native factorization failed (singular, not positive definite)
    slam_gtsam.GtsamError,  # GTSAM's elimination failed (indeterminant system)
    ZeroRangeError,  # an iterate put a landmark on its robot: the bearing is undefined
)
"""What a valid dataset can make the solvers raise: `numerical_failure` turns each into a
one-line `NumericalFailure` (exit code 4)."""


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
            **d.landmark_mapping(),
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
    gauss_newton_config: GaussNewtonConfig | None = None,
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
    gauss_newton_config : GaussNewtonConfig, optional
        The native bearing-range runs' configuration (``compare --lm``, ``--max-iterations``;
        not with a fault); default ``GaussNewtonConfig(prior=prior)``.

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
            gauss_newton_config=gauss_newton_config,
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


def numerical_failure(
    dataset: Dataset, exc: BaseException, *, prior: PriorWeight = "unit"
) -> NumericalFailure:
    """A one-line `NumericalFailure` for ``exc`` (one of `NUMERICAL_ERRORS`) on ``dataset``:
    the dataset, the failure (which names the solver), the estimated condition number at the
    start point and which solver family still works."""
    cond = float("nan")
    if not isinstance(exc, ZeroRangeError):
        A, _ = linearize(dataset, start_point(dataset), prior=prior)
        cond = condition_number(A)
    qr = "QR on A (--method qr_colamd; GTSAM --linear-solver multifrontal_qr)"
    if isinstance(exc, ZeroRangeError):
        advice = (
            "a landmark estimate coincides with its robot, where the bearing and its "
            "Jacobian are undefined: no solver can linearize there"
        )
    elif not np.isfinite(cond):
        advice = (
            "AᵀA is singular or too ill-conditioned to estimate in double precision; "
            f"{qr} may still solve it"
        )
    else:
        normal, on_a = digits_kept(cond**2), digits_kept(cond)
        advice = (
            f"estimated cond(A) = {cond:.1e}, cond(AᵀA) = {cond**2:.1e} at the start point: "
            f"the normal equations keep ~{normal:.0f} digits, {qr} ~{on_a:.0f}"
        )
    return NumericalFailure(f"{about(dataset.name, exc)}; {advice}")
