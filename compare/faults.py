"""Proving the check can fail: typical implementation faults, injected into the native side.

Each fault is a small alternative to one step of native's linearization, built from
native's public building blocks (`native.linear_system`, `native.bearing_range`,
`native.noise`); native's own files are never touched. The faulty linearization is then
run through native's own pipeline: the linear model builds the (faulty) system once at
``x = 0`` and solves it with the chosen solver, the bearing-range model runs
`native.gauss_newton.gauss_newton` with ``linearize_fn``/``cost_fn`` set to the faulty
ones. GTSAM is never modified: it is the reference the faulty native side is judged by.

The catalogue (`FAULTS`), each with the factor type a correct diagnosis must name::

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

Entry points: `inject` (one fault on one dataset, judged: `FaultReport`) and
`compare_dataset` (one dataset's matrix with or without a fault, diagnosed:
`DatasetComparison`, what ``slam-xcheck compare`` prints and `compare.report` draws).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import partial
from typing import Any, Literal, get_args

import numpy as np
import scipy.sparse

import slam_gtsam
from native.bearing_range import (
    bearing_range,
    bearing_range_D_pose_landmark,
    bearing_range_residual,
)
from native.dataset import MODELS, Dataset, Model, Result
from native.gauss_newton import GaussNewtonConfig, gauss_newton
from native.linear_system import (
    PriorWeight,
    assemble_whitened_system,
    build_linear_system,
    landmark_jacobian,
    landmark_measurement,
    odometry_jacobian,
    odometry_measurement,
    prior_sqrt_information,
)
from native.linearization import linearize
from native.noise import sqrt_information, whiten
from native.solvers import ProblemTooLarge, SolverUnavailable
from slam_gtsam import GtsamConfig

from .agreement import Agreement, agree, format_table
from .diagnostics import (
    Diagnosis,
    KindCheck,
    diagnose,
    linearization_breakdown,
    linearization_by_kind,
)
from .linearization import compare_linearization
from .matrix import (
    MARGINAL_VARIABLES,
    MatrixResult,
    NativeSide,
    default_native_methods,
    linear_result,
    run_matrix,
    start_point,
)
from .tolerances import Tolerances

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

FactorKind = Literal["prior", "odometry", "landmark"]
"""Factor types, in measurement order (`compare.linearization.FACTOR_KINDS`)."""

FAULT_NAMES: tuple[str, ...] = get_args(FaultName)


class UnknownFault(ValueError):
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
    rows = [
        (
            f.name,
            ", ".join(f.models),
            ", ".join(f.factor_kinds),
            f.mistake + (f" [shows only with {f.shows_when}]" if f.shows_when else ""),
        )
        for f in FAULTS.values()
    ]
    return "\n".join(format_table(header, rows, indent=""))


# --------------------------------------------------------------------------------------
# The faulty linearization
# --------------------------------------------------------------------------------------


def _sqrt_information(fault: Fault | None, sigma: np.ndarray) -> np.ndarray:
    """The whitening matrix the (faulty) code uses for covariance ``sigma``."""
    name = None if fault is None else fault.name
    if name == "sigma_inverse":
        return np.linalg.inv(sigma)
    if name == "correlation_ignored":
        return np.diag(1.0 / np.sqrt(np.diag(sigma)))
    return sqrt_information(sigma)


def _observations(
    fault: Fault | None, dataset: Dataset, robot: np.ndarray, landmark: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unwhitened observation residuals (n_obs, 2) and Jacobians (n_obs, 2, 4)."""
    name = None if fault is None else fault.name
    z = dataset.measurements
    if dataset.model == "linear":
        residual = z - landmark_measurement(robot, landmark)
        jac = np.broadcast_to(landmark_jacobian(), (dataset.n_observations, 2, 4)).copy()
    else:
        predicted = bearing_range(robot, landmark)
        jac = bearing_range_D_pose_landmark(robot, landmark)
        if name == "bearing_range_swapped":
            predicted, jac = predicted[:, ::-1], jac[:, ::-1, :]
        if name == "bearing_unwrapped":
            residual = z - predicted
        else:
            residual = bearing_range_residual(z, predicted)
    if name == "jacobian_sign":
        jac[:, 0, 0] = -jac[:, 0, 0]
    return residual, jac


def _whitened_parts(
    fault: Fault | None, dataset: Dataset, x: np.ndarray, prior: PriorWeight
) -> dict[str, np.ndarray]:
    """Every whitened block of the (faulty) linearization at ``x``, by name."""
    name = None if fault is None else fault.name
    trajectory, landmarks = dataset.layout.split(x)
    w_prior = prior_sqrt_information(dataset, prior)
    if name == "missing_prior":
        w_prior = np.zeros((2, 2))
    w_odom = _sqrt_information(fault, dataset.sigma_odom)
    w_lm = _sqrt_information(fault, dataset.sigma_landmark)
    r_t, r_next = trajectory[:-1], trajectory[1:]
    if name == "odometry_reversed":
        odom_predicted, odom_jac = odometry_measurement(r_next, r_t), -odometry_jacobian()
    else:
        odom_predicted, odom_jac = odometry_measurement(r_t, r_next), odometry_jacobian()
    landmark_idx = dataset.landmark_idx
    if name == "landmark_off_by_one":
        landmark_idx = (landmark_idx - 1) % dataset.n_landmarks  # numpy's wrap of index -1
    residual, jac = _observations(
        fault, dataset, trajectory[dataset.pose_idx], landmarks[landmark_idx]
    )
    return {
        "prior_sqrt_info": w_prior,
        "prior_residual": w_prior @ (-trajectory[0]),
        "odom_jacobians": np.broadcast_to(w_odom @ odom_jac, (dataset.n_odometry, 2, 4)),
        "odom_residuals": whiten(w_odom, dataset.odom - odom_predicted),
        "obs_landmark_idx": landmark_idx,
        "obs_jacobians": whiten(w_lm, jac),
        "obs_residuals": whiten(w_lm, residual),
    }


def faulty_linearize(
    fault: Fault | None, dataset: Dataset, x: np.ndarray, *, prior: PriorWeight = "unit"
) -> tuple[scipy.sparse.csr_array, np.ndarray]:
    """`native.linearization.linearize` with ``fault`` injected (None: no fault).

    Parameters
    ----------
    fault : Fault or None
        The fault; None reproduces native's linearization exactly (tested).
    dataset : Dataset
    x : ndarray, shape (n_cols,)
        Linearization point [m]. Not modified.
    prior : {'unit', 'odom'}

    Returns
    -------
    A : scipy.sparse.csr_array, shape (M, N)
    b : ndarray, shape (M,)
        Same rows and order as native's; only the faulty blocks differ.
    """
    parts = _whitened_parts(fault, dataset, np.asarray(x, dtype=float), prior)
    A, b = assemble_whitened_system(
        dataset.layout,
        parts["prior_sqrt_info"],
        parts["prior_residual"],
        parts["odom_jacobians"],
        parts["odom_residuals"],
        dataset.pose_idx,
        parts["obs_landmark_idx"],
        parts["obs_jacobians"],
        parts["obs_residuals"],
    )
    assert A.shape == (dataset.n_rows, dataset.n_cols)
    return A, b


def faulty_cost(
    fault: Fault | None, dataset: Dataset, x: np.ndarray, *, prior: PriorWeight = "unit"
) -> float:
    """The cost ``||b(x)||²`` the faulty code computes at ``x`` (no ``A`` built)."""
    parts = _whitened_parts(fault, dataset, np.asarray(x, dtype=float), prior)
    squares = [np.sum(parts[k] ** 2) for k in ("prior_residual", "odom_residuals", "obs_residuals")]
    return float(sum(squares))


# --------------------------------------------------------------------------------------
# The faulty native pipeline
# --------------------------------------------------------------------------------------


def fault_method(method: str, fault: Fault | None) -> str:
    """`Result.method` of a run with ``fault``: ``lu_colamd[sigma_inverse]``."""
    return method if fault is None else f"{method}[{fault.name}]"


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
        Native linear solver (`native.solvers.METHODS`).
    prior : {'unit', 'odom'}
    gauss_newton_config : GaussNewtonConfig, optional
        Bearing-range stopping rules; its ``prior`` is replaced by ``prior``.
    initial : ndarray, shape (n_cols,), optional
        Bearing-range start [m]; default `native.initialization.initial_state`.

    Returns
    -------
    Result
        ``method`` is `fault_method`. A run the fault makes fail (a singular system, an
        undefined bearing, a solver warning) returns NaN estimate and cost, not converged,
        with the failure in ``notes``.

    Raises
    ------
    SolverUnavailable, ProblemTooLarge
        As `native.solvers.solve` (the method cannot run at all, fault or not).
    ValueError
        A fault that does not apply to the model.
    """
    if fault is not None and not fault.applies_to(dataset.model):
        raise ValueError(f"fault {fault.name} does not apply to the {dataset.model} model")
    start = time.perf_counter()
    try:
        # Every warning is a failure of the faulty run (a singular matrix warns, then
        # returns garbage); under pytest's filterwarnings=error it would raise anyway.
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            if dataset.model == "linear":
                result = _solve_linear_system(dataset, fault, method, prior)
            else:
                config = replace(gauss_newton_config or GaussNewtonConfig(), prior=prior)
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
    except Exception as exc:  # any failure of the faulty code is a finding, not a crash
        base = method if dataset.model == "linear" else f"gn/{method}"
        return _failed_result(dataset, fault_method(base, fault), exc, time.perf_counter() - start)
    if fault is None:
        return result
    notes = (f"fault injected: {fault.title}", *result.notes)
    return replace(result, method=fault_method(result.method, fault), notes=notes)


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


def _failed_result(dataset: Dataset, method: str, exc: BaseException, seconds: float) -> Result:
    """A NaN estimate standing for a run that raised ``exc``."""
    nan_traj = np.full((dataset.n_poses, 2), np.nan)
    nan_lms = np.full((dataset.n_landmarks, 2), np.nan)
    message = " ".join(str(exc).split()) or type(exc).__name__
    return Result(
        backend="native",
        method=method,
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
    """`compare.matrix.run_matrix` with ``fault`` injected into every native run.

    The native side is `solve_with_fault` with the fault (`compare.matrix.NativeSide`);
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
        As `compare.matrix.run_matrix`.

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
    linearization = compare_linearization(A, b, blocks, tol, labels=("native", "gtsam"))
    kinds = linearization_by_kind(A, b, blocks, tol)
    timings = {**matrix.timings, "linearization": time.perf_counter() - t}
    return replace(matrix, linearization=linearization, timings=timings), kinds


def changes_answer(
    dataset: Dataset,
    fault: Fault,
    method: str,
    tol: Tolerances | None = None,
    *,
    prior: PriorWeight = "unit",
    faulty: Result | None = None,
) -> Agreement:
    """The faulty run against the unmodified one (same method, same start): the fault's effect.

    ``passed`` is True when the fault leaves estimate and cost within tolerance of the
    unmodified pipeline's: it does not change the answer on this dataset. ``faulty`` may
    pass an already computed faulty run of ``method``.
    """
    tol = Tolerances() if tol is None else tol
    if faulty is None:
        faulty = solve_with_fault(dataset, fault, method, prior=prior)
    clean = solve_with_fault(dataset, None, method, prior=prior)
    return agree(faulty, clean, tol)


FaultStatus = Literal["not applicable", "no effect", "detected", "misdiagnosed", "missed"]
"""Outcome of injecting a fault into one dataset::

    not applicable   the fault cannot occur in this model's code (bearing faults, linear model)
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
    """`compare.diagnostics.diagnose` of `matrix`."""
    effect: Agreement | None = None
    """Faulty against unmodified native (first method): whether the fault changes the
    answer here. None when not applicable or no native method ran."""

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
            return f"{text} (the fault exists in {', '.join(self.fault.models)} code only)"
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
        Native solvers run with the fault; default `compare.matrix.default_native_methods`.
    gtsam_configs, tol, prior, gauss_newton_config, marginal_variables
        As `compare.matrix.run_matrix`.

    Returns
    -------
    FaultReport
        ``status`` says whether the checks caught the fault and the diagnosis named the
        fault's factor types (`FaultStatus`).
    """
    fault = get_fault(fault) if isinstance(fault, str) else fault
    if not fault.applies_to(dataset.model):
        return FaultReport(fault, dataset.name, dataset.model, "not applicable")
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
        base_method = natives[0].method.split("[", 1)[0].removeprefix("gn/")
        effect = changes_answer(dataset, fault, base_method, tol, prior=prior, faulty=natives[0])
    status: FaultStatus
    if matrix.passed:
        status = "missed" if effect is not None and not effect.passed else "no effect"
    elif set(diagnosis.differing_kinds) == set(fault.factor_kinds):
        status = "detected"
    else:
        status = "misdiagnosed"
    return FaultReport(fault, dataset.name, dataset.model, status, matrix, diagnosis, effect)


def fault_json_dict(fault: Fault) -> dict[str, Any]:
    """Plain-JSON form of a catalogue entry."""
    return {
        "name": fault.name,
        "title": fault.title,
        "mistake": fault.mistake,
        "factor_kinds": list(fault.factor_kinds),
        "models": list(fault.models),
        "shows_when": fault.shows_when,
    }


# --------------------------------------------------------------------------------------
# One dataset, with or without a fault
# --------------------------------------------------------------------------------------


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
) -> DatasetComparison:
    """Run one dataset's matrix, or inject ``fault``, and diagnose the outcome.

    Parameters
    ----------
    dataset : Dataset
    methods, configs, reference, prior, marginal_variables
        As `compare.matrix.run_matrix` (``reference`` is ignored with a fault: the faulty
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
        kinds = ()
        if matrix.linearization is not None and not matrix.linearization.passed:
            x0 = start_point(dataset)
            A, b = linearize(dataset, x0, prior=prior)
            kinds = linearization_breakdown(dataset, x0, A, b, tol, prior=prior)
        diagnosis = diagnose(matrix, kinds)
    return DatasetComparison(
        dataset, matrix, diagnosis, fault_report, time.perf_counter() - start, tuple(notes), prior
    )
