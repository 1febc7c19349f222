"""Gauss-Newton and Levenberg-Marquardt on the manifold for planar pose graphs, with any
native linear solver (`native.solvers.registry.solve`).

Each iteration linearizes at ``(poses, landmarks)`` (`native.pose_graph.linearization`),
solves the whitened least-squares problem and retracts (a method that factorizes ``A^T A``
gets it assembled on a structure fixed once per graph, `native.pose_graph.normal_equations`,
never ``A`` itself; the others get ``A``)::

    A delta ~= b                                  Gauss-Newton
    [A; sqrt(lambda) I] delta ~= [b; 0]           Levenberg-Marquardt (GTSAM's lambda I)
    pose_i <- pose_i * expmap(delta_i)  (angle wrapped),   l_j <- l_j + delta_j

Stopping rules, in this order: a step that changes the cost by at most ``cost_tolerance``
of it (converged); a step with ``||delta|| <= step_tolerance (step_tolerance + ||x||)``
(converged); ``max_iterations`` iterations (not converged, the note says what to try). A
Gauss-Newton step that raises the cost by more than ``cost_tolerance`` is reported
(``accepted=False``), the previous iterate kept and the run ends unconverged.

Levenberg-Marquardt is GTSAM's with a fixed lambda factor and a floor::

    gain ratio  rho = (chi2 - chi2(trial)) / (||b||^2 - ||b - A delta||^2)
    accept      rho > min_gain_ratio        lambda <- max(lambda / factor, min_damping)
    reject      otherwise                   lambda <- lambda * factor, solve again
    give up     lambda >= max_damping       (GTSAM's lambdaUpperBound; not converged)

No count of rejections ends the search; the floor keeps lambda within ``factor ** 15`` of
the bound, so a step that needs damping after many accepted ones finds it in a few tries.

LM's stopping rules see the *damped* step: a heavily damped step changes the cost by less
than ``cost_tolerance`` while the gradient is far from zero (victoria_park: LM stops where
one more Gauss-Newton step predicts a chi2 decrease of 1.5e-5, ten times chi2's rounding).
So an LM run that converged by its own rules ends with Gauss-Newton polishing: undamped
steps, each shortened by halving until the cost falls (at most `POLISH_HALVINGS` times),
until the step's predicted decrease is within ``cost_tolerance`` of the cost, no shortened
step lowers it, or `POLISH_STEPS` steps were taken (each in the trace with
``damping = 0``). An LM run that gave up (lambda at its bound, the iteration cap) is left
as it stopped, with its note.

Gauss-Newton linearizes each trial point at once (its cost is ``||b||^2`` of that system,
reused by the next iteration when the step is kept), so its ``cost`` timing includes that
linearization; LM evaluates the cost alone first (it rejects more often).

Reference: Nocedal & Wright, *Numerical Optimization* (2nd ed.), section 10.3; GTSAM
``GaussNewtonOptimizer``, ``LevenbergMarquardtOptimizer`` (``lambdaInitial = 1e-5``,
``lambdaFactor = 10``, ``lambdaUpperBound = 1e5``, ``minModelFidelity = 1e-3``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import scipy.sparse

from ..course.bearing_range import ZeroRangeError
from ..schema.dataset import IterationRecord
from ..schema.pose_graph import PoseGraph, PoseGraphEstimate
from ..solvers.registry import SolverName, SymbolicCache, solve, solver_spec
from . import se2
from .factors import Convention, Derivative
from .initialization import initial_values
from .linearization import WhitenedGraph, cost, linearize, whiten
from .normal_equations import NormalEquationsSolver, normal_equations, normal_equations_structure

Optimizer = Literal["gn", "lm"]
"""Gauss-Newton or Levenberg-Marquardt."""

LM_INITIAL_DAMPING = 1e-5
"""GTSAM's ``lambdaInitial``."""
LM_DAMPING_FACTOR = 10.0
"""GTSAM's ``lambdaFactor``."""
LM_MIN_DAMPING = 1e-10
"""Floor of lambda: ``lambdaInitial / 1e5``, negligible (1e-8 relative) against any ``A^T A``
diagonal above 1e-2, so floored steps are Gauss-Newton's; and a rejection from the floor
reaches `LM_MAX_DAMPING` in 15 tries."""
LM_MAX_DAMPING = 1e5
"""GTSAM's ``lambdaUpperBound``."""
LM_MIN_GAIN_RATIO = 1e-3
"""GTSAM's ``minModelFidelity``."""
_EPS = float(np.finfo(float).eps)
POLISH_STEPS = 20
"""Most Gauss-Newton polishing steps after an LM run (victoria_park needs 1-4 to reach the
optimum to chi2's rounding; each step is one linear solve)."""
POLISH_HALVINGS = 30
"""Most halvings of one polishing step before it is given up (2^-30 ~ 1e-9 of the step)."""


@dataclass(frozen=True)
class PoseGraphSolverConfig:
    """Stopping rules and damping of `solve_pose_graph`."""

    optimizer: Optimizer = "gn"
    """``gn`` or ``lm``."""
    method: SolverName | str = "cholmod"
    """Linear solver of every step (`native.solvers.registry.METHODS`)."""
    convention: Convention = "gtsam"
    """Residual of the relative-pose factors (`native.pose_graph.factors.Convention`)."""
    derivative: Derivative = "exact"
    """Derivative of GTSAM's logmap in the Jacobians: ``exact``, or ``gtsam`` to reproduce
    GTSAM 4.3's cancelling formula (`native.pose_graph.factors.Derivative`)."""
    max_iterations: int = 100
    """Most iterations, counted as GTSAM counts them: a Gauss-Newton step, or an LM
    iteration ending in an accepted step (its rejected tries, each a linear solve in the
    trace, included); GTSAM's default ``maxIterations``. The public files need 4-9 GN steps
    from their own vertices; the margin is for poor starts, where LM may need hundreds
    (victoria_park: ~320). ``0`` returns the start itself, with its chi2, unconverged (a
    user asking for the start written out)."""
    cost_tolerance: float = 1e-13
    """Converged when a step changes the cost by at most this fraction of it. Far tighter
    than GTSAM's default ``relativeErrorTol = 1e-5`` so that the two backends are compared
    at the optimum, not at two stopping points; above the cost's rounding (~1e-15)."""
    step_tolerance: float = 1e-12
    """Converged when ``||delta|| <= step_tolerance (step_tolerance + ||x||)`` (scipy's
    ``xtol`` form on the stacked poses and landmarks): for zero-residual graphs."""
    initial_damping: float = LM_INITIAL_DAMPING
    """LM's starting lambda (GTSAM's ``lambdaInitial``)."""
    damping_factor: float = LM_DAMPING_FACTOR
    """LM's lambda factor after a rejected (x) or accepted (/) step (GTSAM's ``lambdaFactor``
    with ``useFixedLambdaFactor``)."""
    min_damping: float = LM_MIN_DAMPING
    """LM's floor on lambda (GTSAM's ``lambdaLowerBound``, 0 there by default): without it,
    a hundred accepted steps take lambda to ~1e-105, and a step that then needs damping
    waits for a hundred rejections before lambda is of any use."""
    max_damping: float = LM_MAX_DAMPING
    """LM gives up (not converged) when a rejection takes lambda to this (GTSAM's
    ``lambdaUpperBound``): no rejection count ends the search, the bound does."""
    min_gain_ratio: float = LM_MIN_GAIN_RATIO
    """LM accepts a step when the actual cost decrease is more than this fraction of the
    decrease its linearization predicts (GTSAM's ``minModelFidelity``)."""

    def __post_init__(self) -> None:
        if self.optimizer not in ("gn", "lm"):
            raise ValueError(f"optimizer must be 'gn' or 'lm', got {self.optimizer!r}")
        if self.max_iterations < 0:
            raise ValueError(f"max_iterations must be >= 0, got {self.max_iterations}")
        if not self.damping_factor > 1.0:
            raise ValueError(f"damping_factor must be > 1, got {self.damping_factor}")
        if not 0.0 <= self.min_damping <= self.initial_damping < self.max_damping:
            raise ValueError("need 0 <= min_damping <= initial_damping < max_damping")


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """``a . b`` of two vectors without BLAS: OpenBLAS threads ``ddot`` from 10,000 entries,
    and a threaded call between two iterations' other work waits for its sleeping threads
    (median 0.1 ms, up to 12 ms on a loaded 2-core machine, against 0.05 ms on one
    thread), a cost paid at every step of graphs with that many unknowns (manhattan,
    w10000)."""
    return float(np.einsum("i,i->", a, b))


def method_label(config: PoseGraphSolverConfig) -> str:
    """``gn/cholmod``, with ``+g2o`` for g2o's residual convention."""
    suffix = "+g2o" if config.convention == "g2o" else ""
    suffix += "+gtsam_derivative" if config.derivative == "gtsam" else ""
    return f"{config.optimizer}/{config.method}{suffix}"


def retract(
    wg: WhitenedGraph, poses: np.ndarray, landmarks: np.ndarray, delta: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """New ``(poses, landmarks)`` after the step ``delta (wg.n_cols,)``."""
    layout = wg.graph.layout
    if wg.n_cols != layout.n_cols:  # fixed gauge: pose 0 does not move
        delta = np.concatenate([np.zeros(3), delta])
    d_poses, d_landmarks = layout.split(delta)
    return se2.retract(poses, d_poses), landmarks + d_landmarks


def _damped(
    A: scipy.sparse.csr_array, b: np.ndarray, damping: float
) -> tuple[scipy.sparse.csr_array, np.ndarray]:
    """``[A; sqrt(damping) I]``, ``[b; 0]``."""
    n = A.shape[1]
    eye = math.sqrt(damping) * scipy.sparse.eye_array(n, format="csr")
    stacked = scipy.sparse.csr_array(scipy.sparse.vstack([A, eye], format="csr"))
    return stacked, np.concatenate([b, np.zeros(n)])


class _JacobianSteps:
    """Steps from the whitened ``A``, ``b`` (`linearize`): the methods that factorize ``A``."""

    def __init__(self, wg: WhitenedGraph, method: str) -> None:
        self.wg, self.method, self.reuse = wg, method, SymbolicCache()

    def linearize(self, poses: np.ndarray, landmarks: np.ndarray) -> Any:
        return linearize(self.wg, poses, landmarks)

    def cost(self, system: Any) -> float:
        return _dot(system[1], system[1])

    def step(self, system: Any, damping: float) -> tuple[np.ndarray, float]:
        """The step and the cost decrease its linearization predicts,
        ``||b||^2 - ||b - A delta||^2``."""
        A, b = system
        lhs, rhs = _damped(A, b, damping) if damping > 0.0 else (A, b)
        delta = solve(lhs, rhs, self.method, reuse=self.reuse).x
        residual = b - A @ delta
        return delta, _dot(b, b) - _dot(residual, residual)


class _NormalSteps:
    """Steps from ``A^T A``, ``A^T b`` assembled on a fixed structure
    (`native.pose_graph.normal_equations`): the methods that factorize ``A^T A``."""

    def __init__(self, wg: WhitenedGraph, method: str) -> None:
        self.wg = wg
        self.structure = normal_equations_structure(wg)
        self.solver = NormalEquationsSolver(self.structure, method)

    def linearize(self, poses: np.ndarray, landmarks: np.ndarray) -> Any:
        return normal_equations(self.wg, self.structure, poses, landmarks)

    def cost(self, system: Any) -> float:
        return float(system.cost)

    def step(self, system: Any, damping: float) -> tuple[np.ndarray, float]:
        """The step and the cost decrease its linearization predicts: from
        ``(A^T A + lambda I) delta = A^T b``, ``||b||^2 - ||b - A delta||^2 = delta^T A^T b +
        lambda ||delta||^2`` (no product with ``A^T A``)."""
        delta = self.solver.solve(system, damping)
        return delta, _dot(delta, system.Atb) + damping * _dot(delta, delta)


def _steps(wg: WhitenedGraph, method: str) -> _JacobianSteps | _NormalSteps:
    """`_NormalSteps` for a method that factorizes ``A^T A``, else `_JacobianSteps`."""
    if solver_spec(method).factorizes == "AtA":
        return _NormalSteps(wg, method)
    return _JacobianSteps(wg, method)


def _trial_system(
    steps: _JacobianSteps | _NormalSteps, poses: np.ndarray, landmarks: np.ndarray
) -> Any:
    """Linearization at a trial point (its cost is ``||b||^2``), None where a bearing is
    undefined."""
    try:
        return steps.linearize(poses, landmarks)
    except ZeroRangeError:
        return None


def _trial_cost(wg: WhitenedGraph, poses: np.ndarray, landmarks: np.ndarray) -> float:
    """Cost at a trial point, inf where a bearing is undefined."""
    try:
        return cost(wg, poses, landmarks)
    except ZeroRangeError:
        return math.inf


class _Run:
    """The state of one `solve_pose_graph` run, advanced one linear solve at a time."""

    def __init__(
        self,
        wg: WhitenedGraph,
        config: PoseGraphSolverConfig,
        poses: np.ndarray,
        landmarks: np.ndarray,
        timings: dict[str, float],
    ) -> None:
        self.wg, self.config, self.timings = wg, config, timings
        self.lm = config.optimizer == "lm"
        self.poses, self.landmarks = poses, landmarks
        self.cost = cost(wg, poses, landmarks)
        self.steps = _steps(wg, config.method)
        self.damping = config.initial_damping
        self.trace: list[IterationRecord] = []
        self.notes: list[str] = []
        self.iterations = self.rejections = 0
        self.system: Any = None
        self._timing: dict[str, float] = {}

    def run(self, on_iteration: Callable[[int, float], None] | None = None) -> bool:
        """Iterate until a stopping rule holds; whether the run converged.
        ``on_iteration(k, chi2)`` sees each linear solve's outcome (k iterations so far)."""
        while self.iterations < self.config.max_iterations:
            stop = self.step()
            if on_iteration is not None:
                on_iteration(self.iterations, self.cost)
            if stop is not None:
                return stop
        return False

    def _try(self) -> tuple[np.ndarray, float, tuple[np.ndarray, np.ndarray], Any, float]:
        """One linear solve from the current linearization: ``(delta, predicted decrease,
        trial point, its linearization or None, its cost)``, timed into `timings`."""
        steps = self.steps
        t0 = time.perf_counter()
        if self.system is None:
            self.system = steps.linearize(self.poses, self.landmarks)
        t1 = time.perf_counter()
        delta, predicted = steps.step(self.system, self.damping if self.lm else 0.0)
        t2 = time.perf_counter()
        trial = retract(self.wg, self.poses, self.landmarks, delta)
        trial_system = None
        if not self.lm:  # GN keeps (almost) every step: linearize it right away
            trial_system = _trial_system(steps, *trial)
            trial_cost = math.inf if trial_system is None else steps.cost(trial_system)
        else:
            trial_cost = _trial_cost(self.wg, *trial)
        t3 = time.perf_counter()
        self.timings["linearize"] += t1 - t0
        self.timings["solve"] += t2 - t1
        self.timings["cost"] += t3 - t2
        self._timing = {"linearize": t1 - t0, "solve": t2 - t1, "cost": t3 - t2}
        return delta, predicted, trial, trial_system, trial_cost

    def _accepts(self, trial_cost: float, predicted: float) -> bool:
        """GN: the cost did not rise beyond ``cost_tolerance``. LM (GTSAM's rule): the gain
        ratio, actual over predicted decrease, exceeds ``min_gain_ratio``; a step whose
        predicted decrease is at rounding level is accepted unless the cost rose."""
        change = self.cost - trial_cost
        if not math.isfinite(trial_cost):
            return False
        if self.lm and predicted > _EPS * self.cost:
            return change / predicted > self.config.min_gain_ratio
        return change >= -self.config.cost_tolerance * self.cost

    def step(self) -> bool | None:
        """One linear solve and its trial; whether the run converged when it ends."""
        config, current = self.config, self.cost
        delta, predicted, trial, trial_system, trial_cost = self._try()
        step_norm = math.sqrt(_dot(delta, delta))
        accepted = self._accepts(trial_cost, predicted)
        self.trace.append(
            IterationRecord(
                iteration=self.iterations + 1,
                cost_before=current,
                cost_after=trial_cost if accepted else current,
                step_norm=step_norm,
                accepted=accepted,
                damping=self.damping if self.lm else None,
                timings=self._timing,
                trial_cost=trial_cost,
            )
        )
        if not accepted:
            return self._reject(trial_cost)
        self.iterations += 1
        self.rejections = 0
        x_norm = math.sqrt(float(np.sum(self.poses**2) + np.sum(self.landmarks**2)))
        self.poses, self.landmarks = trial
        self.cost = trial_cost
        self.system = trial_system
        if self.lm:  # GTSAM's decreaseLambda with a fixed factor, floored
            self.damping = max(self.damping / config.damping_factor, config.min_damping)
        if abs(current - trial_cost) <= config.cost_tolerance * current or step_norm <= (
            config.step_tolerance * (config.step_tolerance + x_norm)
        ):
            return True
        return None

    def polish(self) -> bool:
        """Gauss-Newton steps with halving after a converged LM run (module docstring);
        whether the last one found nothing left to gain (the predicted decrease within
        ``cost_tolerance``)."""
        config, steps = self.config, self.steps
        for _ in range(POLISH_STEPS):
            if self.system is None:
                self.system = steps.linearize(self.poses, self.landmarks)
            delta, predicted = steps.step(self.system, 0.0)
            if not predicted > config.cost_tolerance * self.cost:
                return True
            scale, current = 1.0, self.cost
            for _ in range(POLISH_HALVINGS):
                trial = retract(self.wg, self.poses, self.landmarks, scale * delta)
                trial_cost = _trial_cost(self.wg, *trial)
                if trial_cost < current:
                    break
                scale /= 2.0
            else:
                return False
            self.trace.append(
                IterationRecord(
                    iteration=self.iterations + 1,
                    cost_before=current,
                    cost_after=trial_cost,
                    step_norm=scale * math.sqrt(_dot(delta, delta)),
                    accepted=True,
                    damping=0.0,
                    trial_cost=trial_cost,
                )
            )
            self.iterations += 1
            self.poses, self.landmarks = trial
            self.cost, self.system = trial_cost, None
        return False

    def _reject(self, trial_cost: float) -> bool | None:
        """A step that raised the cost (GN: stop) or fell short of its prediction (LM: raise
        lambda and retry, until lambda reaches its upper bound)."""
        config = self.config
        self.rejections += 1
        if not self.lm:
            self.iterations += 1
            self.notes.append(
                f"Gauss-Newton step {self.iterations} raised the cost from {self.cost:.9g} to "
                f"{trial_cost:.9g}; stopped at the previous iterate (try --lm)"
            )
            return False
        self.damping *= config.damping_factor
        if self.damping >= config.max_damping:
            self.iterations += 1
            self.notes.append(
                f"LM: no step lowers chi2 {self.cost:.9g} as predicted even with lambda at its "
                f"upper bound {config.max_damping:g} ({self.rejections} rejections in a row): a "
                "local minimum or a start far from the optimum; try --initial chordal"
            )
            return False
        return None


def _start(
    graph: PoseGraph, initial: tuple[np.ndarray, np.ndarray] | None
) -> tuple[np.ndarray, np.ndarray]:
    """Checked copies of ``initial``, else `initial_values`."""
    if initial is None:
        return initial_values(graph)
    poses = np.array(initial[0], dtype=float).reshape(graph.n_poses, 3)
    landmarks = np.array(initial[1], dtype=float).reshape(graph.n_landmarks, 2)
    return poses, landmarks


def solve_pose_graph(
    graph: PoseGraph,
    config: PoseGraphSolverConfig | None = None,
    *,
    initial: tuple[np.ndarray, np.ndarray] | None = None,
    on_iteration: Callable[[int, float], None] | None = None,
) -> PoseGraphEstimate:
    """Minimize the pose graph's ``chi2`` from its initial values.

    Parameters
    ----------
    graph : PoseGraph
    config : PoseGraphSolverConfig, optional
    initial : (poses (n_poses, 3), landmarks (n_landmarks, 2)), optional
        Start; default `native.pose_graph.initialization.initial_values` (the file's vertices, else
        chained odometry and landmarks from their first measurement).
    on_iteration : callable (int, float) -> None, optional
        Called after every linear solve with the iterations so far and the current chi2
        (progress of a long run; the polishing steps are not reported).

    Returns
    -------
    PoseGraphEstimate
        ``backend='native'``, ``method`` `method_label` of ``config``.
    """
    config = config or PoseGraphSolverConfig()
    t_start = time.perf_counter()
    poses, landmarks = _start(graph, initial)
    wg = whiten(graph, poses, config.convention, config.derivative)
    timings = {"initialize": time.perf_counter() - t_start, "linearize": 0.0, "solve": 0.0}
    timings["cost"] = 0.0
    run = _Run(wg, config, poses, landmarks, timings)
    initial_cost = run.cost
    converged = run.run(on_iteration)
    if run.lm and converged:  # an LM run that gave up stays as it stopped, with its note
        before, steps = run.cost, run.iterations
        run.polish()
        if run.iterations > steps:
            run.notes.append(
                f"LM polished by {run.iterations - steps} Gauss-Newton step(s): chi2 "
                f"{before:.12g} -> {run.cost:.12g}"
            )
    if config.max_iterations == 0:
        run.notes.append("max_iterations = 0: the start, not solved")
    elif not converged and run.iterations >= config.max_iterations:
        run.notes.append(
            f"stopped after max_iterations = {config.max_iterations}, chi2 still falling: try "
            f"more iterations (--max-iterations {2 * config.max_iterations}) or a better start "
            "(--initial chordal)"
        )
    timings["total"] = time.perf_counter() - t_start
    return PoseGraphEstimate(
        backend="native",
        method=method_label(config),
        poses=run.poses,
        landmarks=run.landmarks,
        cost=run.cost,
        initial_cost=initial_cost,
        iterations=run.iterations,
        converged=converged,
        trace=tuple(run.trace),
        timings=timings,
        notes=tuple(run.notes),
    )
