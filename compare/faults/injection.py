"""Proving the check can fail: a fault of the catalogue injected into the native side.

Each fault is a small alternative to one step of native's linearization, built from
native's public building blocks (`native.course.linear_system`, `native.course.bearing_range`,
`native.course.noise`); native's own files are never touched. The faulty linearization is then
run through native's own pipeline: the linear model builds the (faulty) system once at
``x = 0`` and solves it with the chosen solver, the bearing-range model runs
`native.solvers.gauss_newton.gauss_newton` with ``linearize_fn``/``cost_fn`` set to the faulty
ones. GTSAM is never modified: it is the reference the faulty native side is judged by.

The course's part of the catalogue (`compare.faults.catalogue.FAULTS`, the entries with
``position`` variables), each with the factor type a correct diagnosis must name::

    jacobian_sign          landmark    d h_x / d r_x of the observation written +1 (linear) /
                                       d bearing / d r_x with the wrong sign (bearing-range)
    sigma_inverse          odometry,   W = Σ⁻¹ instead of Σ^{-1/2}: every measurement
                           landmark    weighted by the inverse covariance twice over
    correlation_ignored    odometry,   W = diag(1/σ): the off-diagonal of Σ dropped
                           landmark    (shows only where Σ is correlated)
    bearing_unwrapped      landmark    z_b - h_b not wrapped to [-π, π) (bearing-range only)
    landmark_off_by_one    landmark    landmarks[idx - 1]: 0-based indices treated as
                                       1-based; numpy's -1 wraps landmark 0 to the last
    bearing_range_swapped  landmark    h(x) and its Jacobian in (range, bearing) order against
                                       measurements in (bearing, range) (bearing-range only)
    missing_prior          prior       the prior rows A[0:2, 0:2] = I never written (zeros)
    odometry_reversed      odometry    odometry predicted as r_t - r_{t+1} (measured t -> t-1)

Whitening faults touch the odometry and landmark factors only; the prior keeps native's
weight (the course's hard-coded identity), so their diagnosis names exactly those two.

A faulty run that raises (a singular system without the prior, a landmark estimate on its
robot) is not an error of this module: it becomes a `Result` with NaN estimate and cost
and the failure in its notes, which every agreement criterion then fails.

Entry point: `inject` (one fault on one dataset, judged: `FaultReport`);
`compare.pipeline.compare_dataset` calls it for ``slam-xcheck compare --inject``.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import partial
from typing import Any, Literal

import numpy as np

import slam_gtsam
from native.course.bearing_range import ZeroRangeError
from native.course.linear_system import PriorWeight, build_linear_system
from native.schema.dataset import Dataset, Result, RunId
from native.schema.results import Optimizer
from native.solvers.gauss_newton import GaussNewtonConfig, gauss_newton
from native.solvers.registry import METHODS, ProblemTooLarge, SolverUnavailable
from slam_gtsam import GtsamConfig

from ..checks.agreement import Agreement, agree
from ..checks.diagnostics import Diagnosis, KindCheck, diagnose, linearization_by_kind
from ..checks.linearization import compare_linearization, rhs_rounding
from ..checks.matrix import (
    MARGINAL_VARIABLES,
    MatrixResult,
    NativeSide,
    default_native_methods,
    linear_result,
    run_matrix,
    start_point,
)
from ..errors import UsageError
from ..problem import course_problem
from ..tolerances import Tolerances
from .catalogue import Fault, check_applies, get_fault
from .linearization import faulty_cost, faulty_linearize

FAULT_EFFECTS: tuple[type[BaseException], ...] = (
    Warning,  # escalated below: a singular matrix warns, then returns garbage
    ArithmeticError,  # overflow or division by zero in the faulty arithmetic
    np.linalg.LinAlgError,  # a singular system (SPQR rank, CHOLMOD not positive definite)
    ZeroRangeError,  # a landmark estimate on its robot: the bearing is undefined
)
"""What a fault may make the native pipeline raise: findings of the faulty run (a NaN
result), not errors of the tool. Anything else — an unknown solver, a bad configuration, a
bug — propagates."""


def _run_id(dataset: Dataset, fault: Fault | None, method: str, config: GaussNewtonConfig) -> RunId:
    """Identity of a (faulty) native run: the same as the unmodified run's, plus the fault."""
    optimizer: Optimizer | None = None
    if dataset.model != "linear":
        optimizer = "lm" if config.lm else "gn"
    return RunId("native", method, optimizer, fault=None if fault is None else fault.name)


def solve_with_fault(
    dataset: Dataset,
    fault: Fault | None,
    method: str,
    *,
    prior: PriorWeight = "unit",
    gauss_newton_config: GaussNewtonConfig | None = None,
    initial: np.ndarray | None = None,
) -> Result:
    """Run native's pipeline with ``method`` and ``fault`` injected (None: unmodified).

    Parameters
    ----------
    dataset : Dataset
    fault : Fault or None
        Must apply to ``dataset.model``.
    method : str
        Native linear solver (`native.solvers.registry.METHODS`).
    prior : {'unit', 'odom'}
    gauss_newton_config : GaussNewtonConfig, optional
        Bearing-range stopping rules; its ``prior`` is replaced by ``prior``.
    initial : ndarray, shape (n_cols,), optional
        Bearing-range start [m]; default `native.course.initialization.initial_state`.

    Returns
    -------
    Result
        ``run`` is the unmodified run's identity with ``fault`` set. A run the fault
        makes fail (`FAULT_EFFECTS`: a singular system, an undefined bearing, a solver
        warning) returns NaN estimate and cost, not converged, with the failure in
        ``notes``; any other exception propagates.

    Raises
    ------
    SolverUnavailable, ProblemTooLarge
        As `native.solvers.registry.solve` (the method cannot run at all, fault or not).
    UsageError
        A fault that does not apply to the dataset (`compare.faults.catalogue.check_applies`),
        or an unknown ``method``.
    """
    if fault is not None:
        check_applies(fault, course_problem(dataset, prior))
    if method not in METHODS:
        raise UsageError(f"unknown solver {method!r}; choose one of {', '.join(METHODS)}")
    config = replace(gauss_newton_config or GaussNewtonConfig(), prior=prior)
    run = _run_id(dataset, fault, method, config)
    start = time.perf_counter()
    try:
        # Every warning is a failure of the faulty run (a singular matrix warns, then
        # returns garbage); under pytest's filterwarnings=error it would raise anyway.
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            if dataset.model == "linear":
                result = _solve_linear_system(dataset, fault, method, prior)
            else:
                result = gauss_newton(
                    dataset,
                    method=method,
                    config=config,
                    initial=initial,
                    linearize_fn=partial(faulty_linearize, fault),
                    cost_fn=partial(faulty_cost, fault),
                )
    except (SolverUnavailable, ProblemTooLarge):
        raise
    except FAULT_EFFECTS as exc:  # the faulty run failed: a finding, not a crash
        return _failed_result(dataset, run, exc, time.perf_counter() - start)
    if fault is None:
        return result
    notes = (f"fault injected: {fault.title}", *result.notes)
    return replace(result, run=run, notes=notes)


def _solve_linear_system(
    dataset: Dataset, fault: Fault | None, method: str, prior: PriorWeight
) -> Result:
    """The linear model: build the (faulty) system at x = 0, solve it once."""
    t0 = time.perf_counter()
    if fault is None:
        system = build_linear_system(dataset, prior=prior)
    else:
        system = faulty_linearize(fault, dataset, np.zeros(dataset.n_cols), prior=prior)
    return linear_result(dataset, system, method, time.perf_counter() - t0)


def _failed_result(dataset: Dataset, run: RunId, exc: BaseException, seconds: float) -> Result:
    """A NaN estimate standing for a run that raised ``exc``."""
    nan_traj = np.full((dataset.n_poses, 2), np.nan)
    nan_lms = np.full((dataset.n_landmarks, 2), np.nan)
    message = " ".join(str(exc).split()) or type(exc).__name__
    return Result(
        run=run,
        model=dataset.model,
        trajectory=nan_traj,
        landmarks=nan_lms,
        cost=float("nan"),
        converged=False,
        timings={"total": seconds},
        notes=(f"failed: {type(exc).__name__}: {message}",),
    )


# --------------------------------------------------------------------------------------
# The matrix with a fault
# --------------------------------------------------------------------------------------


def _run_faulty_matrix(
    dataset: Dataset,
    fault: Fault,
    native_methods: Sequence[str],
    gtsam_configs: Sequence[GtsamConfig] | None = None,
    tol: Tolerances | None = None,
    *,
    prior: PriorWeight = "unit",
    gauss_newton_config: GaussNewtonConfig | None = None,
    check_linearization: bool = True,
    marginal_variables: int | None = MARGINAL_VARIABLES,
) -> tuple[MatrixResult, tuple[KindCheck, ...]]:
    """`compare.checks.matrix.run_matrix` with ``fault`` injected into every native run.

    The native side is `solve_with_fault` with the fault (`compare.checks.matrix.NativeSide`);
    GTSAM runs unmodified and its first result is the reference. Everything is then judged
    exactly as `run_matrix` judges the unmodified native side: the linearization check
    (faulty ``A, b`` at the common start point, also split by factor type here), the
    iteration checks and the marginals (faulty ``AᵀA`` at the faulty solution).

    Parameters
    ----------
    dataset : Dataset
    fault : Fault
        Must apply to ``dataset.model``.
    native_methods : sequence of str
        Native linear solvers, each run with the fault.
    gtsam_configs, tol, prior, gauss_newton_config, check_linearization, marginal_variables
        As `compare.checks.matrix.run_matrix`.

    Returns
    -------
    matrix : MatrixResult
        Native results labelled ``native:<method>[<fault>]``.
    kinds : tuple of KindCheck
        The linearization check split by factor type (empty when not checked).
    """
    tol = Tolerances() if tol is None else tol
    x0 = start_point(dataset)
    faulty_side = NativeSide(
        solve=partial(
            solve_with_fault,
            dataset,
            fault,
            prior=prior,
            gauss_newton_config=gauss_newton_config,
            initial=None if dataset.model == "linear" else x0,
        ),
        linearize=partial(faulty_linearize, fault),
    )
    matrix = run_matrix(
        dataset,
        native_methods,
        gtsam_configs,
        "gtsam",
        tol,
        prior=prior,
        check_linearization=False,
        marginal_variables=marginal_variables,
        native=faulty_side,
    )
    if not check_linearization:
        return matrix, ()
    # run_matrix's own check, done here to split the same A, b and GTSAM blocks by kind.
    t = time.perf_counter()
    A, b = faulty_linearize(fault, dataset, x0, prior=prior)
    blocks = slam_gtsam.linearize_factors(dataset, x0, prior=prior)
    rounding = rhs_rounding(dataset, prior)
    linearization = compare_linearization(
        A, b, blocks, tol, labels=("native", "gtsam"), rounding=rounding, state=x0
    )
    kinds = linearization_by_kind(A, b, blocks, tol, rounding=rounding)
    timings = {**matrix.timings, "linearization": time.perf_counter() - t}
    return replace(matrix, linearization=linearization, timings=timings), kinds


def changes_answer(
    dataset: Dataset,
    fault: Fault,
    method: str,
    *,
    prior: PriorWeight = "unit",
    gauss_newton_config: GaussNewtonConfig | None = None,
    faulty: Result | None = None,
) -> Agreement:
    """The faulty run against the unmodified one (same method, optimizer and start): the
    fault's effect.

    Judged by the agreement rule in the dataset's exact cost
    (`compare.checks.agreement.agree` with `compare.problem.course_problem`): ``passed`` is
    True when the faulty estimate is the unmodified pipeline's optimum to what the arithmetic
    resolves, i.e. the fault does not change the answer on this dataset. ``method`` is the
    native linear solver; ``faulty`` may pass an already computed faulty run of it.
    """
    run = partial(
        solve_with_fault,
        dataset,
        method=method,
        prior=prior,
        gauss_newton_config=gauss_newton_config,
        initial=None if dataset.model == "linear" else start_point(dataset),
    )
    if faulty is None:
        faulty = run(fault)
    return agree(faulty, run(None), course_problem(dataset, prior))


FaultStatus = Literal["not applicable", "no effect", "detected", "misdiagnosed", "missed"]
"""Outcome of injecting a fault into one dataset::

    not applicable   the fault cannot occur in this dataset's problem (a bearing fault on a
                     linear dataset: `Fault.why_not`)
    no effect        every check passes and the answer is unchanged (nothing to detect)
    detected         a check fails and the diagnosis names exactly the fault's factor types
    misdiagnosed     a check fails but the diagnosis names other factor types
    missed           the answer changes but every check passes
"""


@dataclass(frozen=True)
class FaultReport:
    """What happened when one fault was injected into the native side on one dataset."""

    fault: Fault
    """The fault."""
    dataset: str
    """Dataset name."""
    model: str
    """Its measurement model."""
    status: FaultStatus
    """See `FaultStatus`."""
    matrix: MatrixResult | None = None
    """The faulty native side against GTSAM; None when not applicable."""
    diagnosis: Diagnosis | None = None
    """`compare.checks.diagnostics.diagnose` of `matrix`."""
    effect: Agreement | None = None
    """Faulty against unmodified native (first method): whether the fault changes the
    answer here. None when not applicable or no native method ran."""
    reason: str = ""
    """Why the fault does not apply (`Fault.why_not`); "" when it does."""

    @property
    def detected(self) -> bool:
        """True when some check failed (whatever the diagnosis)."""
        return self.status in ("detected", "misdiagnosed")

    @property
    def changes_answer(self) -> bool:
        """True when the faulty estimate or cost differs from the unmodified one."""
        return self.effect is not None and not self.effect.passed

    def headline(self) -> str:
        """One line: fault, dataset, status and the diagnosis summary."""
        text = f"fault {self.fault.name} on {self.dataset}: {self.status.upper()}"
        if self.status == "not applicable":
            return f"{text} ({self.reason or self.fault.where()})"
        if self.status == "no effect":
            why = f"; it shows only with {self.fault.shows_when}" if self.fault.shows_when else ""
            return f"{text} (the answer is unchanged on this dataset{why})"
        expected = ", ".join(self.fault.factor_kinds)
        summary = "" if self.diagnosis is None else f" — {self.diagnosis.summary}"
        return f"{text} [expected: {expected} factors]{summary}"

    def pretty_str(self) -> str:
        """The headline, the diagnosis, then the matrix."""
        lines = [self.headline(), f"  mistake: {self.fault.mistake}"]
        if self.diagnosis is not None and not self.diagnosis.passed:
            lines += ["  " + line for line in self.diagnosis.pretty_str().splitlines()]
        return "\n".join(lines)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "fault": fault_json_dict(self.fault),
            "dataset": self.dataset,
            "model": self.model,
            "status": self.status,
            "detected": self.detected,
            "changes_answer": self.changes_answer,
            "effect": None if self.effect is None else self.effect.to_json_dict(),
            "diagnosis": None if self.diagnosis is None else self.diagnosis.to_json_dict(),
        }


def inject(
    dataset: Dataset,
    fault: Fault | str,
    native_methods: Sequence[str] | None = None,
    gtsam_configs: Sequence[GtsamConfig] | None = None,
    tol: Tolerances | None = None,
    *,
    prior: PriorWeight = "unit",
    gauss_newton_config: GaussNewtonConfig | None = None,
    marginal_variables: int | None = MARGINAL_VARIABLES,
) -> FaultReport:
    """Inject ``fault`` into the native side, compare with GTSAM, diagnose, and judge.

    Parameters
    ----------
    dataset : Dataset
    fault : Fault or str
        A catalogue entry or its name.
    native_methods : sequence of str, optional
        Native solvers run with the fault; default `compare.checks.matrix.default_native_methods`.
    gtsam_configs, tol, prior, gauss_newton_config, marginal_variables
        As `compare.checks.matrix.run_matrix`.

    Returns
    -------
    FaultReport
        ``status`` says whether the checks caught the fault and the diagnosis named the
        fault's factor types (`FaultStatus`).
    """
    fault = get_fault(fault) if isinstance(fault, str) else fault
    why = fault.why_not(course_problem(dataset, prior))
    if why:
        return FaultReport(fault, dataset.name, dataset.model, "not applicable", reason=why)
    tol = Tolerances() if tol is None else tol
    methods = tuple(default_native_methods(dataset) if native_methods is None else native_methods)
    matrix, kinds = _run_faulty_matrix(
        dataset,
        fault,
        methods,
        gtsam_configs,
        tol,
        prior=prior,
        gauss_newton_config=gauss_newton_config,
        marginal_variables=marginal_variables,
    )
    diagnosis = diagnose(matrix, kinds)
    natives = [r for r in matrix.results if r.backend == "native"]
    effect = None
    if natives:
        effect = changes_answer(
            dataset,
            fault,
            natives[0].run.solver,
            prior=prior,
            gauss_newton_config=gauss_newton_config,
            faulty=natives[0],
        )
    status: FaultStatus
    if matrix.passed:
        status = "missed" if effect is not None and not effect.passed else "no effect"
    elif set(diagnosis.differing_kinds) == set(fault.factor_kinds):
        status = "detected"
    else:
        status = "misdiagnosed"
    return FaultReport(fault, dataset.name, dataset.model, status, matrix, diagnosis, effect)


def fault_json_dict(fault: Fault) -> dict[str, Any]:
    """Plain-JSON form of a catalogue entry: ``variables`` and ``factors`` (problem-model
    kinds) say where it applies, ``factor_kinds`` what the diagnosis names, ``models`` the
    datasets it can occur in (``linear``, ``bearing_range``, ``pose_graph``)."""
    return {
        "name": fault.name,
        "title": fault.title,
        "mistake": fault.mistake,
        "variables": fault.variables,
        "factors": list(fault.factors),
        "min_poses": fault.min_poses,
        "factor_kinds": list(fault.factor_kinds),
        "block": fault.block,
        "models": list(fault.models),
        "shows_when": fault.shows_when,
    }
