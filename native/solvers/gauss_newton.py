"""Gauss-Newton (and Levenberg-Marquardt) for either measurement model, any linear solver.

Each iteration linearizes at ``x`` (`native.course.linearization.linearize`), solves the whitened
least-squares problem with a registered solver (`native.solvers.registry.solve`) and steps::

    A dx ~= b                                    Gauss-Newton
    [A; sqrt(lambda) I] dx ~= [b; 0]             Levenberg-Marquardt (damped)
    x <- x + dx

The damped problem is the same least-squares problem with N extra rows, so every course
solver (QR of A, LU of A^T A, ...) handles it unchanged; its normal equations are
``(A^T A + lambda I) dx = A^T b`` (GTSAM's default, non-diagonal damping).

Stopping rules, checked in this order (the first that holds ends the run)::

    gradient   max_j |a_j^T b| / (||a_j|| ||b||) <= gradient_tolerance   at the current x
    cost       |cost_before - cost_after| <= cost_tolerance * cost_before    after a step
    step       ||dx|| <= step_tolerance * (step_tolerance + ||x||)       after a step
    limit      max_iterations linear solves                              (not converged)

The first three are MINPACK's / `scipy.optimize.least_squares`' ``gtol``, ``ftol`` and
``xtol`` tests. A step that raises the cost by more than ``cost_tolerance`` (relative) is
never taken silently: plain Gauss-Newton records it (``accepted=False``), keeps the previous
iterate, stops with ``converged=False`` and says so in `Result.notes`.

Levenberg-Marquardt (``lm=True``) follows GTSAM's ``LevenbergMarquardtOptimizer`` with a
fixed lambda factor::

    gain ratio  rho = (cost - cost(x + dx)) / (||b||^2 - ||b - A dx||^2)
    accept      rho > min_gain_ratio         lambda <- max(lambda / factor, min_damping)
    reject      otherwise                    lambda <- lambda * factor, solve again
    give up     lambda >= max_damping        (not converged: no step lowers the cost)

so no count of rejections ends the search, only lambda's upper bound; the floor keeps
lambda within ``damping_factor ** 15`` of that bound.

Reference: CMU 16-833 "Linear and Nonlinear SLAM Solvers", section 2; Nocedal & Wright,
*Numerical Optimization* (2nd ed.), section 10.3 (Gauss-Newton, Levenberg-Marquardt).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse

from ..course.bearing_range import ZeroRangeError
from ..course.initialization import initial_state
from ..course.linear_system import PriorWeight
from ..course.linearization import WhitenedBlocks, cost, linearize, linearize_blocks
from ..course.structure import SystemStructure, system_structure
from ..schema.dataset import Dataset, IterationRecord, Result, RunId
from .registry import (
    LinearSolution,
    SolverName,
    SymbolicCache,
    solve,
    solve_normal_equations,
    solver_spec,
)

_EPS = float(np.finfo(float).eps)

LinearizeFn = Callable[..., tuple[scipy.sparse.csr_array, np.ndarray]]
"""``(dataset, x, *, prior) -> (A, b)``: as `native.course.linearization.linearize`."""
CostFn = Callable[..., float]
"""``(dataset, x, *, prior) -> cost``, the signature of `native.course.linearization.cost`."""


@dataclass(frozen=True)
class GaussNewtonConfig:
    """Stopping rules and damping of `gauss_newton`; the defaults suit the course files."""

    max_iterations: int = 100
    """Most linear solves (LM's rejected tries included); GTSAM's default ``maxIterations``.
    The course ran a fixed 10; on ``2d_nonlinear`` GN meets the cost test after 6, and the
    margin covers poorer starts while a run that never converges still ends in about a
    second there."""
    cost_tolerance: float = 1e-12
    """Converged when a step changes the cost by at most this fraction of it; a larger
    increase is a cost increase. Must stay above the cost's rounding level (~1e-14 relative
    on the course files: residuals of ~0.05 m differences of ~10 m coordinates), or
    rounding noise at the optimum would read as an increase. On ``2d_nonlinear`` it fires
    after 6 steps with the state 4e-10 m (max-abs) from the fully converged one (GN's linear
    rate there is ~0.04 per step)."""
    step_tolerance: float = 1e-10
    """Converged when ``||dx|| <= step_tolerance (step_tolerance + ||x||)`` (scipy's ``xtol``
    form, relative to the state's size [m]): 7e-9 m for ``2d_nonlinear`` (||x|| = 68 m),
    well above the ~1e-12 m rounding floor of its steps. Needed for zero-residual problems,
    whose cost falls by a large fraction at every step so the cost test never fires."""
    gradient_tolerance: float = 1e-10
    """Converged (before solving) when every column of ``A`` is orthogonal to ``b`` within
    this cosine (MINPACK's ``gtol``): the current ``x`` already solves the linearized problem.
    It ends a linear dataset after its single step. Rounding keeps the cosine ~1e-15 there."""
    lm: bool = False
    """Levenberg-Marquardt damping instead of plain Gauss-Newton."""
    initial_damping: float = 1e-5
    """LM's starting lambda [whitened units^2, i.e. 1/m^2 for unit-whitened metres]; GTSAM's
    ``lambdaInitial``. Negligible against the course's ``A^T A`` diagonal (>= 400), so LM
    takes GN steps until one falls short of its prediction."""
    damping_factor: float = 10.0
    """Factor by which lambda grows after a rejected step and shrinks after an accepted one
    (GTSAM's ``lambdaFactor`` with ``useFixedLambdaFactor``)."""
    min_damping: float = 1e-10
    """Floor of lambda (GTSAM's ``lambdaLowerBound``, 0 there): without it, many accepted
    steps take lambda far below any use, and a step that then needs damping waits for as
    many rejections. 1e-10 is ~1e-12 of the course's ``A^T A`` diagonal: floored steps are
    Gauss-Newton's."""
    max_damping: float = 1e5
    """LM gives up (``converged=False``) when a rejection takes lambda to this (GTSAM's
    ``lambdaUpperBound``): no rejection count ends the search, the bound does."""
    min_gain_ratio: float = 1e-3
    """LM accepts a step when the cost falls by more than this fraction of the decrease its
    linearization predicts (GTSAM's ``minModelFidelity``)."""
    prior: PriorWeight = "unit"
    """Weight of the prior on pose 0 (`native.course.linear_system.PriorWeight`)."""

    def __post_init__(self) -> None:
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")
        for name in ("cost_tolerance", "step_tolerance", "gradient_tolerance"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.min_damping <= self.initial_damping < self.max_damping:
            raise ValueError("need 0 <= min_damping <= initial_damping < max_damping")
        if not self.initial_damping > 0.0:
            raise ValueError(f"initial_damping must be > 0, got {self.initial_damping}")
        if not self.damping_factor > 1.0:
            raise ValueError(f"damping_factor must be > 1, got {self.damping_factor}")


def gradient_cosine(A: scipy.sparse.sparray, b: np.ndarray) -> float:
    """Largest ``|a_j^T b| / (||a_j|| ||b||)`` over the columns ``a_j`` of ``A``.

    0 at a stationary point of ``||A dx - b||^2`` at ``dx = 0``; 0 also when ``b = 0``.
    """
    b_norm = float(np.linalg.norm(b))
    if b_norm == 0.0:
        return 0.0
    A = scipy.sparse.csr_array(A)
    col_norms = np.sqrt(np.asarray(A.multiply(A).sum(axis=0)).ravel())
    g = np.abs(A.T @ b)
    safe = np.where(col_norms > 0.0, col_norms, 1.0)
    return float(np.max(g / safe) / b_norm)


def _damped(
    A: scipy.sparse.sparray, b: np.ndarray, damping: float
) -> tuple[scipy.sparse.csr_array, np.ndarray]:
    """``[A; sqrt(damping) I]``, ``[b; 0]``."""
    n = A.shape[1]
    A_aug = scipy.sparse.vstack(
        [A, math.sqrt(damping) * scipy.sparse.eye_array(n, format="csr")], format="csr"
    )
    return scipy.sparse.csr_array(A_aug), np.concatenate([b, np.zeros(n)])


class _Point:
    """One linearization: ``b``, its cost, and ``A`` or the normal equations on demand.

    From blocks (the default path: normal equations straight from the blocks through the
    dataset's fixed `SystemStructure`) or from a stand-in's ``(A, b)`` (sparse products).
    Each is formed at most once per point, however many LM retries solve it.
    """

    def __init__(
        self,
        b: np.ndarray,
        *,
        blocks: WhitenedBlocks | None = None,
        structure: SystemStructure | None = None,
        A: scipy.sparse.sparray | None = None,
    ) -> None:
        self.b = b
        self.cost = float(b @ b)
        self._blocks, self._structure, self._A = blocks, structure, A
        self._normal: tuple[scipy.sparse.csc_array, np.ndarray] | None = None

    def release(self) -> None:
        """Drop the blocks, ``A`` and the normal equations (Gauss-Newton never solves from
        this point again: its trial point is linearized while they would still be held)."""
        self._blocks = self._structure = self._A = None
        self._normal = None

    def matrix(self) -> tuple[scipy.sparse.sparray, np.ndarray]:
        """``(A, b)``."""
        if self._A is None:
            assert self._blocks is not None
            self._A, _ = self._blocks.system()
        return self._A, self.b

    def normal_equations(self) -> tuple[scipy.sparse.csc_array, np.ndarray]:
        """``(A^T A as CSC, A^T b)``."""
        if self._normal is None:
            if self._blocks is not None and self._structure is not None:
                self._normal = self._structure.normal_equations(self._blocks)
            else:
                A = scipy.sparse.csr_array(self.matrix()[0])
                self._normal = (A.T @ A).tocsc(), A.T @ self.b
        return self._normal

    def gradient_cosine(self, factorizes: str) -> float:
        """`gradient_cosine` from whichever of ``A`` / ``A^T A`` the solver factorizes."""
        if factorizes == "A":
            return gradient_cosine(*self.matrix())
        b_norm = float(np.linalg.norm(self.b))
        if b_norm == 0.0:
            return 0.0
        AtA, Atb = self.normal_equations()
        if self._structure is not None:  # the diagonal's data positions are fixed
            diagonal = AtA.data[self._structure.pattern.diagonal]
        else:
            diagonal = AtA.diagonal()
        col_norms = np.sqrt(diagonal)  # ||a_j|| = sqrt((A^T A)_jj)
        safe = np.where(col_norms > 0.0, col_norms, 1.0)
        return float(np.max(np.abs(Atb) / safe) / b_norm)

    def predicted_decrease(self, dx: np.ndarray, factorizes: str, damping: float) -> float:
        """``||b||^2 - ||b - A dx||^2``, the decrease the linearization predicts for the step
        ``dx`` of ``(A^T A + damping I) dx = A^T b`` (from ``A``, or as ``dx^T A^T b +
        damping ||dx||^2`` from the normal equations)."""
        if factorizes == "A":
            A, b = self.matrix()
            residual = b - A @ dx
            return float(b @ b - residual @ residual)
        Atb = self.normal_equations()[1]
        return float(dx @ Atb + damping * (dx @ dx))

    def solve(
        self, method: str, factorizes: str, damping: float | None, reuse: SymbolicCache
    ) -> LinearSolution:
        """The (damped) Gauss-Newton step from this point."""
        if factorizes == "A":
            A, b = self.matrix()
            A_s, b_s = (A, b) if damping is None else _damped(A, b, damping)
            return solve(A_s, b_s, method, reuse=reuse)
        t0 = time.perf_counter()
        AtA, Atb = self.normal_equations()
        if damping is not None:  # A^T A + lambda I: the normal equations of _damped
            AtA = scipy.sparse.csc_array(AtA + damping * scipy.sparse.eye_array(AtA.shape[0]))
        seconds = time.perf_counter() - t0
        return solve_normal_equations(AtA, Atb, method, reuse=reuse, seconds=seconds)


class _Model:
    """The cost model of one run: linearizations (`_Point`) and trial costs at any state."""

    def __init__(
        self,
        dataset: Dataset,
        config: GaussNewtonConfig,
        linearize_fn: LinearizeFn,
        cost_fn: CostFn,
        totals: dict[str, float],
    ) -> None:
        self.dataset, self.prior = dataset, config.prior
        self.linearize_fn, self.cost_fn = linearize_fn, cost_fn
        self.structure: SystemStructure | None = None
        if linearize_fn is linearize and cost_fn is cost:  # the real model: its fixed structure
            t0 = time.perf_counter()
            self.structure = system_structure(dataset, config.prior)
            totals["structure"] = time.perf_counter() - t0

    def linearized(self, at: np.ndarray) -> _Point:
        """The linearization at ``at``."""
        if self.structure is None:
            A, b = self.linearize_fn(self.dataset, at, prior=self.prior)
            return _Point(b, A=A)
        blocks = linearize_blocks(self.dataset, at, self.structure.weights)
        return _Point(blocks.b, blocks=blocks, structure=self.structure)

    def trial(self, at: np.ndarray) -> tuple[float, _Point | None, str | None]:
        """Cost at a trial point (``inf`` and the reason where the model is undefined) and,
        when it comes with it, its linearization: the next iteration's if accepted."""
        try:
            if self.structure is None:
                return self.cost_fn(self.dataset, at, prior=self.prior), None, None
            candidate = self.linearized(at)
            return candidate.cost, candidate, None
        except ZeroRangeError as exc:
            return math.inf, None, str(exc)


class _Run:
    """The state of one `gauss_newton` run, advanced one linear solve at a time."""

    def __init__(
        self, model: _Model, method: str, config: GaussNewtonConfig, x: np.ndarray
    ) -> None:
        self.model, self.method, self.config = model, method, config
        self.factorizes = solver_spec(method).factorizes
        self.damping = config.initial_damping if config.lm else None
        self.records: list[IterationRecord] = []
        self.notes: list[str] = []
        self.totals = {"structure": 0.0, "linearize": 0.0, "solve": 0.0, "factorize": 0.0}
        self.totals["cost"] = 0.0
        # Every step has the same sparsity pattern: order once; export only the factor kept.
        self.symbolic = SymbolicCache(defer_factor=True, repeated=True, variable_size=2)
        self.kept: LinearSolution | None = None  # the last accepted step's solution
        self.n_solves = self.n_rejected = 0
        self.x = x
        t0 = time.perf_counter()
        self.point = model.linearized(x)
        self.t_linearize = time.perf_counter() - t0
        self.totals["linearize"] += self.t_linearize
        self.cost = self.point.cost

    def run(self) -> tuple[bool, str]:
        """Iterate until a stopping rule holds: ``(converged, reason)``."""
        config = self.config
        while True:
            cosine = self.point.gradient_cosine(self.factorizes)
            if cosine <= config.gradient_tolerance:
                tol = config.gradient_tolerance
                return True, f"gradient cosine {cosine:.2g} <= gradient_tolerance {tol:g}"
            if self.n_solves >= config.max_iterations:
                return False, (
                    f"reached max_iterations={config.max_iterations} without meeting a "
                    f"convergence test: try more (--max-iterations {2 * config.max_iterations})"
                )
            stop = self.step()
            if stop is not None:
                return stop

    def step(self) -> tuple[bool, str] | None:
        """One linear solve and its trial: ``(converged, reason)`` when the run ends."""
        config, c = self.config, self.cost
        t0 = time.perf_counter()
        solution = self.point.solve(self.method, self.factorizes, self.damping, self.symbolic)
        t_solve = time.perf_counter() - t0
        self.n_solves += 1
        dx = solution.x
        x_trial = self.x + dx
        predicted = None
        if self.damping is not None:
            predicted = self.point.predicted_decrease(dx, self.factorizes, self.damping)
        if self.damping is None:  # no retry from this point: free it before linearizing the next
            self.point.release()
        t0 = time.perf_counter()
        c_trial, next_point, undefined = self.model.trial(x_trial)
        t_cost = time.perf_counter() - t0
        self.totals["solve"] += t_solve
        self.totals["cost"] += t_cost
        self.totals["factorize"] += float(
            solution.timings.get("analyze", 0.0) + solution.timings.get("factorize", 0.0)
        )
        step_norm = float(np.linalg.norm(dx))
        timings = {"linearize": self.t_linearize, "solve": t_solve, "cost": t_cost}
        self.t_linearize = 0.0  # charged to the first solve of this linearization only
        record = IterationRecord(self.n_solves, c, c, step_norm, False, self.damping, timings)
        if not self._accepts(c_trial, predicted):
            self.records.append(record)
            why = f"raised the cost from {c:.10g} to {c_trial:.10g}"
            if predicted is not None and c_trial <= c * (1.0 + config.cost_tolerance):
                why = f"lowered the cost by {c - c_trial:.3g}, {predicted:.3g} predicted"
            return self._reject(undefined or why)
        self.records.append(replace(record, cost_after=c_trial, accepted=True))
        self.x, self.kept, self.cost = x_trial, solution, c_trial
        change = abs(c - c_trial)
        if self.damping is not None:  # GTSAM's decreaseLambda with a fixed factor, floored
            self.damping = max(self.damping / config.damping_factor, config.min_damping)
        if change <= config.cost_tolerance * c:
            rel = change / c if c > 0 else 0.0
            return (
                True,
                f"relative cost change {rel:.2g} <= cost_tolerance {config.cost_tolerance:g}",
            )
        if step_norm <= config.step_tolerance * (config.step_tolerance + np.linalg.norm(self.x)):
            return (
                True,
                f"step norm {step_norm:.2g} m <= step_tolerance {config.step_tolerance:g} (rel.)",
            )
        if next_point is None:  # a stand-in cost: linearize the accepted point afresh
            t0 = time.perf_counter()
            next_point = self.model.linearized(self.x)
            self.t_linearize = time.perf_counter() - t0
            self.totals["linearize"] += self.t_linearize
        self.point = next_point
        return None

    def _accepts(self, c_trial: float, predicted: float | None) -> bool:
        """GN: the cost did not rise beyond ``cost_tolerance``. LM (GTSAM's rule): the gain
        ratio, actual over predicted decrease, exceeds ``min_gain_ratio``; a step whose
        predicted decrease is at rounding level is accepted unless the cost rose."""
        c = self.cost
        if not math.isfinite(c_trial):
            return False
        if predicted is not None and predicted > _EPS * c:
            return (c - c_trial) / predicted > self.config.min_gain_ratio
        return c_trial <= c * (1.0 + self.config.cost_tolerance)

    def _reject(self, why: str) -> tuple[bool, str] | None:
        """A rejected step: GN stops, LM raises the damping and retries until the damping
        reaches its upper bound."""
        if self.damping is None:
            self.notes.append(
                f"iteration {self.n_solves}: the Gauss-Newton step {why}; kept the previous "
                "iterate (try Levenberg-Marquardt, --lm)"
            )
            return False, "stopped at a cost increase"
        self.n_rejected += 1
        self.damping *= self.config.damping_factor
        if self.damping >= self.config.max_damping:
            return False, (
                f"damping reached its upper bound max_damping={self.config.max_damping:g}: no "
                f"step lowers the cost as predicted (last rejected: {why}); a local minimum or "
                "a start far from the optimum"
            )
        return None


def _start(dataset: Dataset, initial: np.ndarray | None) -> np.ndarray:
    """The starting state: a checked copy of ``initial``, else `initial_state`."""
    if initial is None:
        return initial_state(dataset)
    x = np.array(initial, dtype=float).reshape(-1)  # a copy: never alias the caller's
    dataset.layout.split(x)  # shape check
    return x


def gauss_newton(
    dataset: Dataset,
    *,
    method: SolverName | str = "lu_colamd",
    config: GaussNewtonConfig = GaussNewtonConfig(),
    initial: np.ndarray | None = None,
    linearize_fn: LinearizeFn = linearize,
    cost_fn: CostFn = cost,
) -> Result:
    """Minimize the project cost by Gauss-Newton (or LM) from ``initial``.

    Parameters
    ----------
    dataset : Dataset
        Linear or bearing-range (a linear dataset converges in one step).
    method : str
        Linear solver for every step, one of `native.solvers.registry.METHODS`.
    config : GaussNewtonConfig
        Stopping rules and damping.
    initial : ndarray, shape (n_cols,), optional
        Starting state [m]; default `native.course.initialization.initial_state` (odometry chain,
        landmarks from their first observation). Not modified.
    linearize_fn, cost_fn : callable, optional
        Stand-ins for `native.course.linearization.linearize` and
        `~native.course.linearization.cost` with the same signatures
        (``(dataset, x, *, prior)``), e.g. deliberately faulty ones that show a cross-check
        failing. Default: the real ones.

    Returns
    -------
    Result
        ``backend='native'``, ``method='gn/<method>'`` or ``'lm/<method>'``; final cost, number
        of linear solves, ``converged``, the per-iteration `IterationRecord` trace (timings
        ``linearize``, ``solve``, ``cost`` [s]), summed ``timings`` (plus ``factorize`` and
        ``total``), the last accepted step's factor, and notes with the stopping reason.

    Raises
    ------
    ValueError
        Bad ``initial`` or unknown method; `native.course.bearing_range.ZeroRangeError` when the
        initial state has a landmark on top of its robot.
    native.solvers.registry.SolverUnavailable
        The method's optional dependency is missing.
    """
    t_start = time.perf_counter()
    x = _start(dataset, initial)
    totals: dict[str, float] = {}
    model = _Model(dataset, config, linearize_fn, cost_fn, totals)
    run = _Run(model, method, config, x)
    run.totals.update(totals)
    converged, stop = run.run()
    notes = run.notes
    if run.n_rejected:
        notes.append(
            f"Levenberg-Marquardt rejected {run.n_rejected} step(s) that did not lower the "
            "cost as predicted and increased the damping"
        )
    notes.append(("converged: " if converged else "not converged: ") + stop)
    kept = run.kept
    if kept is not None:  # the one factor exported (CHOLMOD's L), inside the total
        kept = kept.with_factor()
    trajectory, landmarks = dataset.layout.split(run.x)
    run.totals["total"] = time.perf_counter() - t_start
    return Result(
        run=RunId("native", method, "lm" if config.lm else "gn"),
        model=dataset.model,
        trajectory=trajectory,
        landmarks=landmarks,
        cost=run.cost,
        iterations=run.n_solves,
        converged=converged,
        timings=run.totals,
        trace=tuple(run.records),
        factor=None if kept is None else kept.factor,
        factor_nnz=None if kept is None else kept.factor_nnz,
        notes=tuple(notes),
    )
