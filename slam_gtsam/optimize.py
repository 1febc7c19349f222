"""Solve a dataset with GTSAM and return the shared `native.schema.dataset.Result`.

Two paths, chosen by `GtsamConfig.optimizer` in `solve` (one dispatch):

``direct`` (linear model)
    linearize the graph once at the initial point, eliminate the `GaussianFactorGraph`
    into a Bayes tree (multifrontal) or Bayes net (sequential) with Cholesky or QR, back
    substitute: ``x = x0 + δ``. The same calls as ``GaussianFactorGraph.optimize(ordering[,
    gtsam.EliminateQR])``, split so each phase is timed.
``gn`` / ``lm`` / ``dogleg``
    GTSAM's optimizer with explicit parameters (ordering, linear solver, tolerances,
    iteration cap), driven by a manual ``iterate()`` loop that mirrors
    ``NonlinearOptimizer::defaultOptimize`` (plus `GtsamConfig.step_tol`) and records the
    cost after every iteration.

Costs are in the project's units, ``cost = 2 · graph.error`` (GTSAM's error is ½Σ‖·‖²),
evaluated at the (x, y) estimate with headings 0 (see `graph.course_cost`).

Timings [s]: ``build`` (graph), ``ordering``, then ``linearize``/``eliminate``/
``back_substitute`` (direct) or ``optimize`` (the whole iterate loop; GTSAM's optimizers
linearize inside ``iterate()``, so no separate ``linearize`` figure exists there), split
into ``iterate`` (GTSAM's own ``iterate()`` calls) and ``glue`` (ours: extracting the
estimate from `gtsam.Values` after every iteration; the trace's project costs are
evaluated after the clock stops), and
``total`` (the whole call, including validation; it excludes our project costs of the
result and the trace, evaluated from the estimates after the clock stops, assembling
`Result.factor` from the conditionals and, for iterative runs, the one extra elimination at
the estimate that produces it).
"""

from __future__ import annotations

import math
import time
from typing import cast

import gtsam
import numpy as np
import scipy.sparse

from native.schema import Dataset, DatasetError, IterationRecord, Result

from .config import ConfigError, GtsamConfig, LinearSolver, OrderingName, assert_never
from .errors import check_constrained, gtsam_errors
from .factor import triangular_factor
from .graph import FactorGraph, build_graph, course_cost
from .initialization import initial_state
from .keys import n_keys, natural_ordering
from .values import headings, state_from_values, values_from_state

_SOLVER_TYPE: dict[str, str] = {
    "multifrontal_cholesky": "MULTIFRONTAL_CHOLESKY",
    "multifrontal_qr": "MULTIFRONTAL_QR",
    "sequential_cholesky": "SEQUENTIAL_CHOLESKY",
    "sequential_qr": "SEQUENTIAL_QR",
}
_OPTIMIZER_NAME = {"gn": "Gauss-Newton", "lm": "Levenberg-Marquardt", "dogleg": "Dogleg"}


def solve(
    dataset: Dataset,
    config: GtsamConfig | None = None,
    initial: np.ndarray | None = None,
    *,
    graph: FactorGraph | None = None,
) -> Result:
    """Solve ``dataset`` with GTSAM.

    Parameters
    ----------
    dataset : Dataset
    config : GtsamConfig, optional
        Optimizer, ordering, linear solver, tolerances, prior weight, heading hold;
        default ``GtsamConfig()``.
    initial : ndarray, shape (n_cols,), optional
        Initial state in native column order [m]; default `initial_state` (chained
        odometry, first observation). The direct linear solve gives the same answer from
        any start (up to rounding); iterative runs start exactly here.
    graph : FactorGraph, optional
        ``build_graph(dataset, config.prior, heading_sigma=config.heading_sigma,
        odometry_heading_sigma=config.odometry_heading_sigma)`` already built (it is not
        modified), e.g. shared with the checks that run after the solve; then
        ``timings['build']`` is 0. Built here otherwise.

    Returns
    -------
    Result
        ``backend='gtsam'``, ``method=config.label`` (optimizer resolved), trajectory
        (n_poses, 2), landmarks (n_landmarks, 2), cost, iterations, trace, timings,
        factor (GTSAM's upper-triangular R in elimination order as a scipy CSR matrix, see
        `slam_gtsam.factor`) and its nnz, unless ``config.factor`` is False.

    Raises
    ------
    DatasetError
        An unconstrained variable, or an optimizer that does not apply to the model.
    GtsamError
        GTSAM failed (indeterminant system, ...); one line naming the variable.
    """
    start = time.perf_counter()
    try:
        config = (config or GtsamConfig()).resolved(dataset.model)
    except ConfigError as exc:
        raise DatasetError(f"{dataset.name}: {exc}") from None
    check_constrained(dataset)
    x0 = initial_state(dataset) if initial is None else _initial(dataset, initial)
    timings: dict[str, float] = {}
    fg = _graph(dataset, config, graph, timings)
    optimizer = config.optimizer
    if optimizer == "direct":
        x, (bayes, ordering), trace, converged, notes = _solve_direct(
            dataset, fg, config, x0, timings
        )
        timings["total"] = time.perf_counter() - start
    elif optimizer in ("gn", "lm", "dogleg"):
        x, ordering, steps, converged, notes = _solve_iterative(dataset, fg, config, x0, timings)
        timings["total"] = time.perf_counter() - start
        trace, bayes = _trace(dataset, fg.graph, x0, steps), None
    else:  # pragma: no cover - resolved() never leaves None
        assert_never(optimizer)  # type: ignore[arg-type]
    cost = course_cost(dataset, fg.graph, x)  # ours, after the clock (as the trace's)
    factor = _factor(dataset, fg, config, x, bayes, ordering, notes) if config.factor else None
    trajectory, landmarks = dataset.layout.split(x)
    return Result(
        run=config.run_id,
        model=dataset.model,
        trajectory=trajectory,
        landmarks=landmarks,
        cost=cost,
        iterations=max(len(trace), 1),
        converged=converged,
        timings=timings,
        trace=tuple(trace),
        factor=factor,
        factor_nnz=None if factor is None else int(factor.nnz),
        notes=tuple(notes),
    )


def _graph(
    dataset: Dataset, config: GtsamConfig, graph: FactorGraph | None, timings: dict[str, float]
) -> FactorGraph:
    """``graph``, else the dataset's graph built now (``timings['build']``, 0 if given)."""
    t = time.perf_counter()
    if graph is not None:
        timings["build"] = 0.0
        return graph
    fg = build_graph(
        dataset,
        config.prior,
        heading_sigma=config.heading_sigma,
        odometry_heading_sigma=config.odometry_heading_sigma,
    )
    timings["build"] = time.perf_counter() - t
    return fg


def _factor(
    dataset: Dataset,
    fg: FactorGraph,
    config: GtsamConfig,
    x: np.ndarray,
    bayes: gtsam.GaussianBayesTree | gtsam.GaussianBayesNet | None,
    ordering: gtsam.Ordering,
    notes: list[str],
) -> scipy.sparse.csr_array:
    """GTSAM's R at ``x`` (`Result.factor`), noted in ``notes``."""
    if bayes is None:
        # GTSAM's optimizers keep their Bayes tree to themselves: eliminate once more at
        # the estimate with the same ordering and solver, after the clock has stopped.
        with gtsam_errors(dataset, f"eliminating ({config.linear_solver})"):
            linear = fg.graph.linearize(values_from_state(dataset, x))
            bayes = eliminate(linear, ordering, config.linear_solver)
    notes.append(
        "factor: GTSAM's R in its elimination order"
        + (" (3 columns per pose: x, y, θ)" if dataset.model == "bearing_range" else "")
    )
    return triangular_factor(dataset, bayes, ordering)


# --------------------------------------------------------------------------------------
# Orderings and elimination
# --------------------------------------------------------------------------------------


def ordering_for(
    name: OrderingName,
    dataset: Dataset,
    graph: gtsam.NonlinearFactorGraph | gtsam.GaussianFactorGraph,
) -> gtsam.Ordering:
    """The elimination ordering ``name`` for a nonlinear or linearized graph of ``dataset``.

    COLAMD and METIS come from GTSAM (``Ordering.Colamd*``/``Ordering.Metis*``);
    ``natural`` is the explicit sorted-key (= native column) `natural_ordering`.
    """
    if name == "colamd":
        if isinstance(graph, gtsam.GaussianFactorGraph):
            ordering = gtsam.Ordering.ColamdGaussianFactorGraph(graph)
        else:
            ordering = gtsam.Ordering.ColamdNonlinearFactorGraph(graph)
    elif name == "metis":
        if isinstance(graph, gtsam.GaussianFactorGraph):
            ordering = gtsam.Ordering.MetisGaussianFactorGraph(graph)
        else:
            ordering = gtsam.Ordering.MetisNonlinearFactorGraph(graph)
    elif name == "natural":
        ordering = natural_ordering(dataset.layout)
    else:
        assert_never(name)
    assert ordering.size() == n_keys(dataset.layout), (ordering.size(), n_keys(dataset.layout))
    return ordering


def eliminate(
    linear: gtsam.GaussianFactorGraph, ordering: gtsam.Ordering, solver: LinearSolver
) -> gtsam.GaussianBayesTree | gtsam.GaussianBayesNet:
    """Eliminate a linearized graph: Bayes tree (multifrontal) or Bayes net (sequential).

    Cholesky is GTSAM's default elimination function (``EliminatePreferCholesky``, which
    falls back to QR only for constrained noise models); QR passes ``gtsam.EliminateQR``.
    """
    if solver == "multifrontal_cholesky":
        return linear.eliminateMultifrontal(ordering)
    if solver == "multifrontal_qr":
        return linear.eliminateMultifrontal(ordering, gtsam.EliminateQR)
    if solver == "sequential_cholesky":
        return linear.eliminateSequential(ordering)
    if solver == "sequential_qr":
        return linear.eliminateSequential(ordering, gtsam.EliminateQR)
    assert_never(solver)


# --------------------------------------------------------------------------------------
# Direct (linear model)
# --------------------------------------------------------------------------------------


def _solve_direct(
    dataset: Dataset,
    fg: FactorGraph,
    config: GtsamConfig,
    x0: np.ndarray,
    timings: dict[str, float],
) -> tuple[
    np.ndarray,
    tuple[gtsam.GaussianBayesTree | gtsam.GaussianBayesNet, gtsam.Ordering],
    list[IterationRecord],
    bool,
    list[str],
]:
    keys = list(range(n_keys(dataset.layout)))
    values = values_from_state(dataset, x0)
    with gtsam_errors(dataset, "linearizing"):
        t = time.perf_counter()
        linear = fg.graph.linearize(values)
        timings["linearize"] = time.perf_counter() - t
    with gtsam_errors(dataset, f"computing the {config.ordering} ordering"):
        t = time.perf_counter()
        ordering = ordering_for(config.ordering, dataset, linear)
        timings["ordering"] = time.perf_counter() - t
    with gtsam_errors(dataset, f"eliminating ({config.linear_solver})"):
        t = time.perf_counter()
        bayes = eliminate(linear, ordering, config.linear_solver)
        timings["eliminate"] = time.perf_counter() - t
        t = time.perf_counter()
        delta = bayes.optimize()
        timings["back_substitute"] = time.perf_counter() - t
    x = x0 + np.asarray(delta.vector(keys), dtype=float).reshape(-1)
    return x, (bayes, ordering), [], True, []


# --------------------------------------------------------------------------------------
# Iterative (GN, LM, Dogleg)
# --------------------------------------------------------------------------------------


def optimizer_params(
    config: GtsamConfig, ordering: gtsam.Ordering
) -> gtsam.NonlinearOptimizerParams:
    """GTSAM parameters for ``config`` (optimizer resolved) with an explicit ordering."""
    optimizer = config.optimizer
    params: gtsam.NonlinearOptimizerParams
    if optimizer == "gn":
        params = gtsam.GaussNewtonParams()
    elif optimizer == "lm":
        lm_params = gtsam.LevenbergMarquardtParams()
        lm_params.setlambdaInitial(config.lm_lambda_initial)
        params = lm_params
    elif optimizer == "dogleg":
        params = gtsam.DoglegParams()
    else:
        raise ValueError(f"optimizer {optimizer!r} has no GTSAM parameters")
    params.setOrdering(ordering)
    params.setLinearSolverType(_SOLVER_TYPE[config.linear_solver])
    params.setMaxIterations(config.max_iterations)
    params.setRelativeErrorTol(config.relative_error_tol)
    params.setAbsoluteErrorTol(config.absolute_error_tol)
    params.setErrorTol(0.0)
    return params


def make_optimizer(
    config: GtsamConfig,
    graph: gtsam.NonlinearFactorGraph,
    values: gtsam.Values,
    params: gtsam.NonlinearOptimizerParams,
) -> gtsam.NonlinearOptimizer:
    """GTSAM's optimizer for ``config.optimizer`` (resolved) over ``graph`` from ``values``,
    with ``params`` from `optimizer_params` (of the optimizer's own class; the stubs only
    know the base class here). Shared by the course graphs and the pose graphs."""
    if config.optimizer == "gn":
        return gtsam.GaussNewtonOptimizer(graph, values, cast(gtsam.GaussNewtonParams, params))
    if config.optimizer == "lm":
        lm_params = cast(gtsam.LevenbergMarquardtParams, params)
        return gtsam.LevenbergMarquardtOptimizer(graph, values, lm_params)
    return gtsam.DoglegOptimizer(graph, values, cast(gtsam.DoglegParams, params))


Step = tuple[np.ndarray, float, "float | None"]
"""One iterate() of `_solve_iterative`: the estimate after it, its seconds, LM's lambda
before it (None for the other optimizers)."""


def _solve_iterative(
    dataset: Dataset,
    fg: FactorGraph,
    config: GtsamConfig,
    x0: np.ndarray,
    timings: dict[str, float],
) -> tuple[np.ndarray, gtsam.Ordering, list[Step], bool, list[str]]:
    assert config.optimizer in _OPTIMIZER_NAME
    name = _OPTIMIZER_NAME[config.optimizer]
    graph = fg.graph
    with gtsam_errors(dataset, f"computing the {config.ordering} ordering"):
        t = time.perf_counter()
        ordering = ordering_for(config.ordering, dataset, graph)
        timings["ordering"] = time.perf_counter() - t
    params = optimizer_params(config, ordering)
    notes: list[str] = []
    converged = False
    with gtsam_errors(dataset, name):
        t = time.perf_counter()
        optimizer = make_optimizer(config, graph, values_from_state(dataset, x0), params)
        x = x0
        error = optimizer.error()
        iterate_seconds = 0.0
        # The project costs of the trace are evaluated from these after the clock stops
        # (`_trace`): they are ours, not GTSAM's work.
        steps: list[Step] = []
        while optimizer.iterations() < config.max_iterations:
            damping = (
                cast(gtsam.LevenbergMarquardtOptimizer, optimizer).lambda_()
                if config.optimizer == "lm"
                else None
            )
            t_iter = time.perf_counter()
            optimizer.iterate()
            elapsed = time.perf_counter() - t_iter
            iterate_seconds += elapsed
            new_error = optimizer.error()
            x_new = state_from_values(dataset, optimizer.values())
            steps.append((x_new, elapsed, damping))
            x_before, x = x, x_new
            if not math.isfinite(new_error):
                notes.append(f"{name}: error became non-finite at iteration {len(steps)}")
                break
            if gtsam.checkConvergence(params, error, new_error):
                converged = True
                break
            if np.abs(x_new - x_before).max() <= config.step_tol:
                converged = True
                break
            error = new_error
        timings["optimize"] = time.perf_counter() - t
        timings["iterate"] = iterate_seconds  # GTSAM's own work: its iterate() calls
        timings["glue"] = timings["optimize"] - iterate_seconds  # ours: Values -> numpy
    if not converged and math.isfinite(error):
        notes.append(
            f"{name} stopped at max_iterations={config.max_iterations} before the "
            "error-decrease tolerances were met"
        )
    if dataset.model == "bearing_range":
        theta = headings(dataset, optimizer.values())
        notes.append(
            f"heading hold (σθ = {config.heading_sigma:g} rad): max |θ| = "
            f"{float(np.max(np.abs(theta))):.2g} rad at the estimate"
        )
    return x, ordering, steps, converged, notes


def _trace(
    dataset: Dataset, graph: gtsam.NonlinearFactorGraph, x0: np.ndarray, steps: list[Step]
) -> list[IterationRecord]:
    """The iteration records of `_solve_iterative`'s steps, with the project cost before and
    after each (`course_cost`)."""
    trace: list[IterationRecord] = []
    cost, x_before = course_cost(dataset, graph, x0), x0
    for x_new, elapsed, damping in steps:
        cost_new = course_cost(dataset, graph, x_new)
        step_norm = float(np.linalg.norm(x_new - x_before))
        trace.append(
            IterationRecord(
                iteration=len(trace) + 1,
                cost_before=cost,
                cost_after=cost_new,
                step_norm=step_norm,
                # LM/Dogleg leave the values unchanged when they reject every step;
                # plain GN always steps, and a cost increase is reported here.
                accepted=step_norm > 0.0 and not cost_new > cost,
                damping=damping,
                timings={"iterate": elapsed},
            )
        )
        cost, x_before = cost_new, x_new
    return trace


def _initial(dataset: Dataset, initial: np.ndarray) -> np.ndarray:
    x0 = np.array(initial, dtype=float).reshape(-1)
    if x0.shape != (dataset.n_cols,):
        raise DatasetError(
            f"{dataset.name}: initial state has {x0.size} entries, expected n_cols = "
            f"{dataset.n_cols}"
        )
    if not np.all(np.isfinite(x0)):
        raise DatasetError(f"{dataset.name}: initial state has a non-finite entry")
    return x0
