"""The agreement matrix: every native solver × every GTSAM configuration on one dataset.

One call solves the dataset with each requested native method and GTSAM configuration,
then judges::

    versus reference   every result against the one chosen reference (`agree`)
    cells              every native result against every GTSAM result (`agree`)
    linearization      native's A, b against GTSAM's factors at the common start point
    iterations         bearing-range: every native Gauss-Newton run against every GTSAM
                       ``gn`` run, cost after each iteration (both start from the same x0)
    marginals          2×2 blocks from native's AᵀA (at its solution) against GTSAM's

Work is not repeated: for the linear model native's whitened system is built once and
handed to each solver (the linearization check reuses it); for bearing-range every run
starts from native's `initial_state`, passed to GTSAM as ``initial``. GTSAM's graph for the
linearization check and the marginals is built once for both.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import cache, partial
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse

import slam_gtsam
from compare.bench.machine import classify_blas, mapped_libraries
from native.course.initialization import initial_state
from native.course.linear_system import PriorWeight, build_linear_system
from native.course.linearization import linearize
from native.linear import solution_result
from native.schema.dataset import Dataset, Result
from native.solvers.gauss_newton import GaussNewtonConfig, LinearizeFn, gauss_newton
from native.solvers.registry import ProblemTooLarge, SolverUnavailable, available_methods, solve
from slam_gtsam import GtsamConfig
from slam_gtsam.config import HEADING_SIGMA

from ..errors import UsageError
from ..problem import course_problem
from ..tolerances import Tolerances
from .agreement import Agreement, Check, Judge
from .iterations import IterationCheck, compare_iterations
from .linearization import LinearizationCheck, compare_linearization, rhs_rounding
from .marginals import MarginalCheck, native_against_gtsam
from .marginals import spaced_ids as spaced_ids
from .summary import figures, summary_table, worst_shape

PINV_MAX_COLS = 1000
"""``pinv`` joins the default native methods only up to this many state columns: it
inverts the dense N×N AᵀA (on ``2d_linear``, N = 2200: ~1 s and 230 MB, against ~0.1 s for
the sparse methods). Ask for it by name to run it anyway."""

SPQR_METHODS = ("qr", "qr_colamd")
"""The native methods that factorize A with SuiteSparseQR. On the reference BLAS SPQR's
dense fronts run unblocked: on ``2d_linear`` the two took ~1.5 s with it against ~0.5 s
with OpenBLAS (serial); `left_out_methods` leaves them out of the default matrix there."""

MARGINAL_VARIABLES = 100
"""Default number of poses and of landmarks whose marginals are compared, evenly spaced
(all of them when there are fewer). Each costs two sparse solves per side."""


@dataclass(frozen=True)
class NativeSide:
    """A stand-in for native's pipeline in `run_matrix`, e.g. one with a fault injected
    (`compare.faults`)."""

    solve: Callable[[str], Result]
    """``method -> Result``: one run with native linear solver ``method`` from
    `start_point`. May raise `native.solvers.registry.SolverUnavailable` or ``ProblemTooLarge``
    (the method is then skipped with the reason)."""
    linearize: LinearizeFn
    """``(dataset, x, *, prior) -> (A, b)``, the linearization `solve` uses: the
    linearization check at the start point and the marginals at the solution use it."""


@dataclass(frozen=True)
class MatrixResult:
    """Everything `run_matrix` computed on one dataset."""

    dataset: str
    """Dataset name."""
    model: str
    """Measurement model."""
    reference: str
    """Label of the reference result."""
    results: tuple[Result, ...]
    """Native results (in method order), then GTSAM results (in configuration order)."""
    versus_reference: tuple[Agreement, ...]
    """Every other result against the reference."""
    cells: tuple[Agreement, ...]
    """Every native result against every GTSAM result, native-major."""
    linearization: LinearizationCheck | None
    """Native's system against GTSAM's factors at the common start point (None if skipped)."""
    iterations: tuple[IterationCheck, ...]
    """Bearing-range: native Gauss-Newton vs GTSAM ``gn`` runs; empty for the linear model."""
    marginals: MarginalCheck | None
    """Native vs GTSAM marginal blocks at their solutions (None if skipped)."""
    skipped: tuple[str, ...]
    """Methods, configurations or checks not run, each with the reason."""
    timings: dict[str, float] = field(default_factory=dict)
    """Seconds per phase: ``native``, ``gtsam``, ``linearization``, ``marginals``, ``compare``."""

    @property
    def checks(self) -> tuple[Check, ...]:
        """Every verdict object (each has ``passed``, ``criteria`` and ``pretty_str()``)."""
        extra = tuple(c for c in (self.linearization, self.marginals) if c is not None)
        return (*self.versus_reference, *self.cells, *self.iterations, *extra)

    @property
    def passed(self) -> bool:
        """True when every check passed."""
        return all(c.passed for c in self.checks)

    def result(self, label: str) -> Result:
        """The result with this label (``native:qr_colamd``)."""
        for r in self.results:
            if r.label == label:
                return r
        raise KeyError(f"no result {label!r}; have {', '.join(r.label for r in self.results)}")

    def cell(self, native_label: str, gtsam_label: str) -> Agreement:
        """The agreement of one native result with one GTSAM result, by label."""
        for c in self.cells:
            if c.a_label == native_label and c.b_label == gtsam_label:
                return c
        raise KeyError(f"no cell {native_label} x {gtsam_label}")

    def worst_figures(self) -> dict[str, tuple[float, str]]:
        """Per criterion name, the largest value over every check and which pair it was."""
        worst: dict[str, tuple[float, str]] = {}
        for check in self.checks:
            for c in check.criteria:
                if c.name not in worst or not c.value <= worst[c.name][0]:
                    worst[c.name] = (c.value, f"{check.a_label} vs {check.b_label}")
        return worst

    def pretty_str(self) -> str:
        """Summary table against the reference, then every failing check in full (once)."""
        n_native = sum(r.backend == "native" for r in self.results)
        n_gtsam = len(self.results) - n_native
        verdict = "AGREE" if self.passed else "DISAGREE"
        lines = [
            f"{self.dataset} ({self.model}): {verdict} — {n_native} native x {n_gtsam} GTSAM, "
            f"reference {self.reference}"
        ]
        lines += summary_table(self.versus_reference)
        failing_cells = [c for c in self.cells if not c.passed]
        lines.append(
            f"  cells native x GTSAM: {len(self.cells) - len(failing_cells)} of "
            f"{len(self.cells)} agree"
            + (f"; worst shape {worst_shape(self.cells):.2e} m" if self.cells else "")
        )
        for check in (self.linearization, self.marginals):
            if check is not None:
                first = check.pretty_str().splitlines()[0]
                lines.append(f"  {first} ({figures(check.criteria)})")
        if self.iterations:
            bad = [c for c in self.iterations if not c.passed]
            worst = max(max(c.relative) for c in self.iterations)
            lines.append(
                f"  iterations: {len(self.iterations) - len(bad)} of {len(self.iterations)} "
                f"run pairs agree at every iteration (worst relative cost {worst:.2e})"
            )
        lines += [f"  skipped {s}" for s in self.skipped]
        # A cell against the reference is the same pair as a row above: show it once.
        shown = {(a.a_label, a.b_label) for a in self.versus_reference}
        new_cells = [c for c in failing_cells if (c.a_label, c.b_label) not in shown]
        details = [*self.versus_reference, *new_cells, *self.iterations]
        details += [c for c in (self.linearization, self.marginals) if c is not None]
        for check in details:
            if not check.passed:
                lines += ["", check.pretty_str()]
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.pretty_str()

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form (results without their estimates)."""
        return {
            "dataset": self.dataset,
            "model": self.model,
            "reference": self.reference,
            "passed": self.passed,
            "results": [r.to_json_dict(include_estimate=False) for r in self.results],
            "versus_reference": [a.to_json_dict() for a in self.versus_reference],
            "cells": [a.to_json_dict() for a in self.cells],
            "linearization": _json_or_none(self.linearization),
            "iterations": [c.to_json_dict() for c in self.iterations],
            "marginals": _json_or_none(self.marginals),
            "skipped": list(self.skipped),
            "timings": dict(self.timings),
        }


def default_native_methods(dataset: Dataset) -> tuple[str, ...]:
    """Every installed native method but those `left_out_methods` names."""
    left_out = left_out_methods(dataset)
    return tuple(m for m in available_methods() if m not in left_out)


def left_out_methods(dataset: Dataset) -> dict[str, str]:
    """Installed methods the default matrix leaves out on ``dataset``, each with the reason.

    ``pinv`` above `PINV_MAX_COLS` columns; the SPQR methods (`SPQR_METHODS`) where
    SuiteSparse calls the reference BLAS (`spqr_on_reference_blas`). Asked for by name
    (``--methods``), they run anyway.
    """
    installed = available_methods()
    out: dict[str, str] = {}
    if "pinv" in installed and dataset.n_cols > PINV_MAX_COLS:
        out["pinv"] = (
            f"N = {dataset.n_cols} > {PINV_MAX_COLS} columns makes its dense inverse the "
            "slowest step"
        )
    spqr = [m for m in SPQR_METHODS if m in installed]
    blas = spqr_on_reference_blas() if spqr else None
    for method in spqr if blas is not None else ():
        out[method] = (
            f"SPQR calls the reference BLAS here ({blas}), unblocked: several times slower "
            "than on OpenBLAS (libopenblas0-serial)"
        )
    return out


def spqr_on_reference_blas() -> str | None:
    """The real path of the BLAS SuiteSparse calls if it is the reference (Netlib) BLAS.

    SPQR and CHOLMOD link the system ``libblas.so.3`` (Debian's alternative: the reference
    BLAS or OpenBLAS), not the OpenBLAS that numpy's and scipy's wheels bundle. With
    ``sparseqr`` loaded, that library is the ``libblas.so*`` mapped into this process
    (``/proc/self/maps``); None when it is another BLAS or cannot be told (no /proc).
    """
    with contextlib.suppress(ImportError, OSError):
        importlib.import_module("sparseqr")
    for path in _mapped_blas():
        real = os.path.realpath(path)
        if classify_blas(real).startswith("reference"):
            return real
    return None


def run_matrix(
    dataset: Dataset,
    native_methods: Sequence[str] | None = None,
    gtsam_configs: Sequence[GtsamConfig] | None = None,
    reference: str | None = None,
    tol: Tolerances | None = None,
    *,
    prior: PriorWeight = "unit",
    gauss_newton_config: GaussNewtonConfig | None = None,
    check_linearization: bool = True,
    marginal_variables: int | None = MARGINAL_VARIABLES,
    native: NativeSide | None = None,
) -> MatrixResult:
    """Solve ``dataset`` natively and with GTSAM in every requested way and judge it all.

    Parameters
    ----------
    dataset : Dataset
    native_methods : sequence of str, optional
        Native linear solvers (`native.solvers.registry.METHODS`); for bearing-range each drives a
        Gauss-Newton run. Default `default_native_methods`.
    gtsam_configs : sequence of GtsamConfig, optional
        GTSAM configurations; default the single default configuration. Pass
        ``slam_gtsam.configurations(dataset.model)`` for all of them; configurations that
        do not apply to the model are skipped with the reason.
    reference : str, optional
        Label of the reference result (``gtsam:direct/colamd/multifrontal_cholesky``,
        ``native:qr_colamd``), or just ``native`` / ``gtsam`` for the first of that
        backend. Default: the first GTSAM result.
    tol : Tolerances, optional
    prior : {'unit', 'odom'}
        Weight of the prior on pose 0, the same for both sides (overrides the configs').
    gauss_newton_config : GaussNewtonConfig, optional
        Native Gauss-Newton stopping rules (bearing-range); its ``prior`` is set to ``prior``.
    check_linearization : bool
        Compare the per-factor linearizations at the start point.
    marginal_variables : int or None
        Compare the marginals of up to this many poses and as many landmarks (evenly
        spaced) of the first native result with a finite cost; None skips the marginal
        check. A native ``AᵀA`` that cannot be factorized (singular, a warning) skips it
        with the reason.
    native : NativeSide, optional
        Run the native side this way instead of native's own pipeline (the linear
        model's system built once and solved by each method, Gauss-Newton from
        `start_point` for bearing-range); ``gauss_newton_config`` then does not apply.

    Returns
    -------
    MatrixResult

    Raises
    ------
    ValueError
        Unknown reference label or native method, or nothing left to compare.
    """
    tol = Tolerances() if tol is None else tol
    methods = tuple(default_native_methods(dataset) if native_methods is None else native_methods)
    configs = tuple((GtsamConfig(),) if gtsam_configs is None else gtsam_configs)
    x0 = start_point(dataset)
    solved = _solve_both(dataset, methods, configs, x0, prior, gauss_newton_config, native)
    results = (*solved.native_results, *solved.gtsam_results)
    if not results:
        raise UsageError(f"{dataset.name}: no method or configuration could be run")
    ref = _pick_reference(results, reference)
    return _judge(dataset, solved, ref, x0, tol, prior, check_linearization, marginal_variables)


@dataclass(frozen=True, eq=False)
class _Solved:
    """Both backends' runs of `run_matrix`, and what the checks reuse from them."""

    native: NativeSide
    system: tuple[scipy.sparse.csr_array, np.ndarray] | None
    """The linear model's (A, b), built once; None for bearing-range."""
    native_results: tuple[Result, ...]
    gtsam_results: tuple[Result, ...]
    gtsam_configs: tuple[GtsamConfig, ...]
    """The resolved configurations of `gtsam_results`."""
    graph: Callable[..., slam_gtsam.FactorGraph]
    """GTSAM's graph per heading hold, cached (`_gtsam_results`)."""
    skipped: list[str]
    timings: dict[str, float]


def _solve_both(
    dataset: Dataset,
    methods: tuple[str, ...],
    configs: tuple[GtsamConfig, ...],
    x0: np.ndarray,
    prior: PriorWeight,
    gauss_newton_config: GaussNewtonConfig | None,
    native: NativeSide | None,
) -> _Solved:
    """Every native method, then every GTSAM configuration, from ``x0``, timed."""
    skipped: list[str] = []
    timings: dict[str, float] = {}
    t = time.perf_counter()
    system = None
    if native is None:
        native, system = _native_pipeline(dataset, x0, prior, gauss_newton_config)
    native_results = _run_methods(native, methods, skipped)
    timings["native"] = time.perf_counter() - t

    t = time.perf_counter()
    # One GTSAM graph per heading hold, shared by GTSAM's solves, the linearization check
    # and the marginals (none of them modifies it).
    graph = cache(partial(slam_gtsam.build_graph, dataset, prior))
    gtsam_results, gtsam_configs_run = _gtsam_results(dataset, configs, x0, prior, skipped, graph)
    timings["gtsam"] = time.perf_counter() - t
    return _Solved(
        native, system, native_results, gtsam_results, gtsam_configs_run, graph, skipped, timings
    )


def _judge(
    dataset: Dataset,
    solved: _Solved,
    ref: Result,
    x0: np.ndarray,
    tol: Tolerances,
    prior: PriorWeight,
    check_linearization: bool,
    marginal_variables: int | None,
) -> MatrixResult:
    """`run_matrix`'s checks of the runs in ``solved`` against ``ref`` and each other."""
    timings, skipped = solved.timings, solved.skipped
    natives, gtsams = solved.native_results, solved.gtsam_results
    results = (*natives, *gtsams)
    t = time.perf_counter()
    judge = Judge(course_problem(dataset, prior))
    versus = tuple(judge.agree(r, ref) for r in results if r is not ref)
    cells = tuple(judge.agree(n, g) for n in natives for g in gtsams)
    iterations = _iteration_checks(dataset, solved, x0, prior, tol)
    timings["compare"] = time.perf_counter() - t

    linearization = None
    if check_linearization:
        t = time.perf_counter()
        system = solved.system
        A, b = system if system is not None else solved.native.linearize(dataset, x0, prior=prior)
        linearization = _linearization_check(dataset, x0, (A, b), prior, tol, solved.graph)
        timings["linearization"] = time.perf_counter() - t

    marginals = None
    finite = [n for n in natives if np.isfinite(n.cost)]
    if marginal_variables is not None and finite and gtsams:
        t = time.perf_counter()
        marginals = native_against_gtsam(
            dataset,
            finite[0],
            solved.system,
            solved.native.linearize,
            gtsams[0],
            solved.gtsam_configs[0],
            marginal_variables,
            tol,
            skipped,
            solved.graph,
        )
        timings["marginals"] = time.perf_counter() - t

    return MatrixResult(
        dataset=dataset.name,
        model=dataset.model,
        reference=ref.label,
        results=results,
        versus_reference=versus,
        cells=cells,
        linearization=linearization,
        iterations=iterations,
        marginals=marginals,
        skipped=tuple(skipped),
        timings=timings,
    )


def _iteration_checks(
    dataset: Dataset,
    solved: _Solved,
    x0: np.ndarray,
    prior: PriorWeight,
    tol: Tolerances,
) -> tuple[IterationCheck, ...]:
    """Bearing-range: native Gauss-Newton runs against GTSAM ``gn`` runs, step by step from
    GTSAM's iterates (`compare.checks.iterations`): every native run against the first GTSAM
    ``gn`` configuration, and every other GTSAM ``gn`` configuration against the first native
    run — each run judged, without the full product (each pair costs a factorization and a
    GTSAM iteration per iterate)."""
    if dataset.model != "bearing_range":
        return ()
    natives = [n for n in solved.native_results if n.trace and n.run.optimizer == "gn"]
    gtsams = [
        (g, c)
        for g, c in zip(solved.gtsam_results, solved.gtsam_configs, strict=True)
        if g.run.optimizer == "gn"
    ]
    if not natives or not gtsams:
        return ()
    pairs = [(n, gtsams[0]) for n in natives] + [(natives[0], gc) for gc in gtsams[1:]]
    return tuple(
        compare_iterations(
            n,
            g,
            tol,
            dataset=dataset,
            prior=prior,
            initial=x0,
            config=config,
            linearize_fn=solved.native.linearize,
        )
        for n, (g, config) in pairs
    )


def _linearization_check(
    dataset: Dataset,
    x0: np.ndarray,
    system: tuple[scipy.sparse.csr_array, np.ndarray],
    prior: PriorWeight,
    tol: Tolerances,
    graph: Callable[..., slam_gtsam.FactorGraph],
) -> LinearizationCheck:
    """Native's ``(A, b)`` at ``x0`` against GTSAM's factors there (its cached ``graph``)."""
    A, b = system
    reference_blocks = slam_gtsam.linearize_factors(
        dataset,
        x0,
        prior=prior,
        graph=graph(heading_sigma=HEADING_SIGMA, odometry_heading_sigma=HEADING_SIGMA),
    )
    return compare_linearization(
        A, b, reference_blocks, tol, rounding=rhs_rounding(dataset, prior), state=x0
    )


def _mapped_blas() -> list[str]:
    """Paths of the mapped shared libraries named ``libblas.so*`` (the system BLAS)."""
    return [p for p in mapped_libraries() if Path(p).name.startswith("libblas.so")]


def start_point(dataset: Dataset) -> np.ndarray:
    """The matrix's common start: 0 (linear), `native.initial_state` (bearing-range); (N,)."""
    return np.zeros(dataset.n_cols) if dataset.model == "linear" else initial_state(dataset)


def linear_result(
    dataset: Dataset,
    system: tuple[scipy.sparse.csr_array, np.ndarray],
    method: str,
    t_build: float = 0.0,
) -> Result:
    """One native linear solve of a built whitened system as a `Result`.

    Parameters
    ----------
    dataset : Dataset
    system : (A, b)
        ``A`` scipy sparse, shape (M, N), and ``b``, shape (M,): the whitened system.
    method : str
        Native linear solver (`native.solvers.registry.METHODS`).
    t_build : float
        Seconds spent building ``system``, charged to ``timings['build']`` and ``total``.

    Returns
    -------
    Result
        ``backend='native'``, ``cost = ||A x - b||²``, the solver's timings and factor.
    """
    A, b = system
    solution = solve(A, b, method)
    timings = {"build": t_build, **solution.timings, "total": t_build + solution.seconds}
    return solution_result(dataset, method, system, solution, timings)


def _native_pipeline(
    dataset: Dataset, x0: np.ndarray, prior: PriorWeight, gn_config: GaussNewtonConfig | None
) -> tuple[NativeSide, tuple[scipy.sparse.csr_array, np.ndarray] | None]:
    """Native's own pipeline, and the linear model's (A, b) built once (None for
    bearing-range, whose runs are Gauss-Newton from ``x0``)."""
    if dataset.model == "linear":
        t = time.perf_counter()
        system = build_linear_system(dataset, prior=prior)
        t_build = time.perf_counter() - t
        solve_system = partial(linear_result, dataset, system, t_build=t_build)
        return NativeSide(solve=solve_system, linearize=linearize), system
    config = GaussNewtonConfig(prior=prior) if gn_config is None else gn_config
    config = replace(config, prior=prior)

    def run_gauss_newton(method: str) -> Result:
        return gauss_newton(dataset, method=method, config=config, initial=x0)

    return NativeSide(solve=run_gauss_newton, linearize=linearize), None


def _run_methods(
    native: NativeSide, methods: tuple[str, ...], skipped: list[str]
) -> tuple[Result, ...]:
    """``native.solve`` of every method; one that cannot run at all is skipped."""
    out: list[Result] = []
    for method in methods:
        try:
            out.append(native.solve(method))
        except (SolverUnavailable, ProblemTooLarge) as exc:
            skipped.append(f"native:{method}: {exc}")
    return tuple(out)


def _gtsam_results(
    dataset: Dataset,
    configs: tuple[GtsamConfig, ...],
    x0: np.ndarray,
    prior: PriorWeight,
    skipped: list[str],
    graph: Callable[..., slam_gtsam.FactorGraph],
) -> tuple[tuple[Result, ...], tuple[GtsamConfig, ...]]:
    """GTSAM results and the resolved configurations that produced them; ``graph(heading_sigma=,
    odometry_heading_sigma=)`` gives the (cached) graph of ``dataset`` with ``prior``."""
    results, used = [], []
    for config in configs:
        try:
            config = replace(config, prior=prior).resolved(dataset.model)
        except slam_gtsam.ConfigError as exc:
            skipped.append(f"gtsam:{config.label}: {exc}")
            continue
        shared = graph(
            heading_sigma=config.heading_sigma, odometry_heading_sigma=config.odometry_heading_sigma
        )
        results.append(slam_gtsam.solve(dataset, config, initial=x0, graph=shared))
        used.append(config)
    return tuple(results), tuple(used)


def _pick_reference(results: tuple[Result, ...], reference: str | None) -> Result:
    if reference is None:
        gtsam = [r for r in results if r.backend == "gtsam"]
        return gtsam[0] if gtsam else results[0]
    for r in results:
        if reference in (r.label, r.backend, r.method):
            return r
    if reference in ("native", "gtsam"):
        raise UsageError(f"no {reference} result could be run to be the reference")
    raise UsageError(
        f"unknown reference {reference!r}; choose one of {', '.join(r.label for r in results)}"
    )


def _json_or_none(check: LinearizationCheck | MarginalCheck | None) -> dict[str, Any] | None:
    return None if check is None else check.to_json_dict()
