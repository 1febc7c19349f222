"""How GTSAM solves a dataset: optimizer, variable ordering, linear solver, stopping rule,
and how the bearing-range graph holds the robot heading.

`GtsamConfig` is the single configuration object; `configurations` lists every one that
applies to a measurement model (the matrix `compare` and the benchmarks run).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal, NoReturn, get_args

from native.schema import MODELS, Model, RunId

Optimizer = Literal["direct", "gn", "lm", "dogleg"]
"""``direct``: linearize once and eliminate the `GaussianFactorGraph` (linear model only);
``gn``/``lm``/``dogleg``: GTSAM's `GaussNewtonOptimizer`, `LevenbergMarquardtOptimizer`,
`DoglegOptimizer`."""

OrderingName = Literal["colamd", "metis", "natural"]
"""Elimination ordering: GTSAM's COLAMD, METIS, or the natural (sorted-key = native column)
order passed as an explicit `gtsam.Ordering`."""

LinearSolver = Literal[
    "multifrontal_cholesky", "multifrontal_qr", "sequential_cholesky", "sequential_qr"
]
"""Elimination of the linearized graph: Bayes tree (multifrontal) or Bayes net (sequential),
each with GTSAM's Cholesky (``EliminatePreferCholesky``) or Householder QR (``EliminateQR``)
dense frontal factorization."""

PriorWeight = Literal["unit", "odom"]
"""Weight of the prior anchoring pose 0 at the origin: identity covariance (the course's
``A[0:2, 0:2] = I``) or the odometry covariance Σ_odom. Same meaning as on the native side."""

OPTIMIZERS: tuple[str, ...] = get_args(Optimizer)
ORDERINGS: tuple[str, ...] = get_args(OrderingName)
LINEAR_SOLVERS: tuple[str, ...] = get_args(LinearSolver)
PRIOR_WEIGHTS: tuple[str, ...] = get_args(PriorWeight)

DEFAULT_OPTIMIZER: dict[str, Optimizer] = {"linear": "direct", "bearing_range": "gn"}
"""Optimizer used when `GtsamConfig.optimizer` is None, per model."""

GTSAM_DEFAULT_TOLERANCE = 1e-5
"""GTSAM's own default relative and absolute error-decrease tolerances
(`NonlinearOptimizerParams`); with them Gauss-Newton stops after 3 iterations on
``2d_nonlinear`` while the course runs 10."""

HEADING_SIGMA = 1e-6
"""Default σ [rad] of the heading-hold factors (see `GtsamConfig.heading_sigma`)."""


class ConfigError(ValueError):
    """A `GtsamConfig` that cannot be used; the message is one line naming the field."""


@dataclass(frozen=True)
class GtsamConfig:
    """How `slam_gtsam.solve` runs GTSAM on a dataset.

    The stopping rule is GTSAM's own (`gtsam.checkConvergence`, as in
    ``NonlinearOptimizer::defaultOptimize``): stop when an iteration decreases the error by
    at most ``relative_error_tol`` relatively or ``absolute_error_tol`` absolutely (an
    increase always stops), or after ``max_iterations``; plus one of ours, ``step_tol``.
    """

    optimizer: Optimizer | None = None
    """Solver; None picks ``direct`` for the linear model and ``gn`` for bearing-range
    (`DEFAULT_OPTIMIZER`). ``direct`` is invalid for bearing-range."""
    ordering: OrderingName = "colamd"
    """Elimination ordering. COLAMD is GTSAM's default; ``natural`` is the native column
    order (poses, then landmarks)."""
    linear_solver: LinearSolver = "multifrontal_cholesky"
    """Elimination algorithm; multifrontal Cholesky is GTSAM's default."""
    max_iterations: int = 100
    """Iteration cap of ``gn``/``lm``/``dogleg`` (ignored by ``direct``). A safety net, not
    the stopping rule: on the course files and the project's datasets every optimizer stops
    on the error rule within 8 iterations."""
    relative_error_tol: float = 0.0
    """Stop when ``(error_before - error_after) / error_before <= relative_error_tol``
    (0 disables the test, as in GTSAM). GTSAM's default is 1e-5
    (`GTSAM_DEFAULT_TOLERANCE`): Gauss-Newton then stops after 3 iterations on
    ``2d_nonlinear``, 7e-6 m short of the optimum. Any positive value stops early for a
    deeper reason: the error resolves the estimate only to ~√ε of its scale (a step of
    δ whitened units changes it by δ²/2), while these non-zero-residual problems converge
    linearly (×~30 per Gauss-Newton iteration). Measured against the exact optimum:
    1e-12 leaves GN 4.2e-10 m short on ``2d_nonlinear`` and 2.3e-9 m on
    ``sim_bearing_range``; with 0 it runs one or two iterations more, to 2.5e-11 and
    5e-11 m (the heading-hold floor)."""
    absolute_error_tol: float = 0.0
    """Stop when ``error_before - error_after <= absolute_error_tol`` (GTSAM's error, ½ of
    the project's cost; GTSAM's default 1e-5). With 0 the run stops at the first iteration
    that does not lower the error, i.e. once the changes are at rounding level; that last
    iteration is in the trace (``accepted=False``) and its estimate is kept, being at the
    optimum to rounding (LM/Dogleg keep their previous values when they reject a step)."""
    step_tol: float = 1e-10
    """Also stop when an iteration moves no coordinate by more than this [m] (max |Δx|,
    headings excluded). Not one of GTSAM's rules: it stops the rounding-level iterations
    that the error rule cannot tell from progress (Gauss-Newton on the linear model would
    otherwise take 2-6 iterations at random, ~0.4 s each on ``2d_linear``). 1e-10 m is
    below every agreement figure of the project (direct solvers spread 2e-10 m on
    ``2d_linear``) and above the heading-hold floor (~3e-11 m)."""
    lm_lambda_initial: float = 1e-5
    """Levenberg-Marquardt's initial damping λ (GTSAM's default, kept). LM damps with λ·I,
    and the map's rigid offset is so weakly determined by the unit prior (eigenvalue
    ~1/n_variables) that the damped steps leave part of it uncorrected once the cost can no
    longer see it: |r0| ends 1.7e-6 m (``2d_linear``) / 2.2e-7 m (``2d_linear_loop``) from
    the undamped solution while the shape agrees to 3e-10 m. 1e-7 brings the offset to
    ~3e-10 m. GN, Dogleg and the direct solve have no damping and agree to ~1e-10 m."""
    prior: PriorWeight = "unit"
    """Weight of the prior on pose 0; same meaning as native's ``prior``."""
    factor: bool = True
    """Hand out GTSAM's triangular factor as `Result.factor` (and its nnz). Assembling it
    is outside the timed phases but not free: ~35 ms on ``2d_linear``, and for iterative
    runs one more elimination at the estimate (GTSAM's optimizers do not expose theirs),
    up to seconds with QR on the natural ordering. False leaves ``factor`` and
    ``factor_nnz`` None."""
    heading_sigma: float = HEADING_SIGMA
    """Bearing-range only. Standard deviation [rad] of the `PoseRotationPrior2D` at heading
    0 on every pose: the course robot has no heading (it always faces +x), GTSAM's `Pose2`
    does. A free heading makes the system indeterminant; a hard constraint (0.0, GTSAM's
    `noiseModel.Constrained`) solves but breaks `Marginals` for poses (all-zero blocks per
    key, wrong ones from a joint marginal: 0.1 m² off on ``2d_nonlinear``); the soft
    1e-6 rad gives the course's (x, y) marginals to ~1e-10 and moves x/y by ~2e-11 m on
    ``2d_nonlinear`` (the effect scales as σ²; tested against an exact heading-free
    formulation to < 1e-8 m). Larger values let bearings rotate the robot: 1e-4 moves x/y
    by 2e-7 m."""
    odometry_heading_sigma: float = HEADING_SIGMA
    """Bearing-range only. Standard deviation [rad] of the heading component of each
    `BetweenFactorPose2` odometry factor (measured heading change 0); its (x, y) block is
    Σ_odom. Tight like `heading_sigma`: a loose value (1.0) adds rounding noise to
    Gauss-Newton's error near the optimum for no benefit."""

    def __post_init__(self) -> None:
        _choice("optimizer", self.optimizer, OPTIMIZERS, allow_none=True)
        _choice("ordering", self.ordering, ORDERINGS)
        _choice("linear_solver", self.linear_solver, LINEAR_SOLVERS)
        _choice("prior", self.prior, PRIOR_WEIGHTS)
        if isinstance(self.max_iterations, bool) or not isinstance(self.max_iterations, int):
            raise ConfigError(f"max_iterations must be an integer, got {self.max_iterations!r}")
        if self.max_iterations < 1:
            raise ConfigError(f"max_iterations must be at least 1, got {self.max_iterations}")
        if not (isinstance(self.lm_lambda_initial, int | float) and self.lm_lambda_initial > 0):
            raise ConfigError(f"lm_lambda_initial must be > 0, got {self.lm_lambda_initial!r}")
        for name in ("relative_error_tol", "absolute_error_tol", "step_tol"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and value >= 0.0):
                raise ConfigError(f"{name} must be a non-negative number, got {value!r}")
        for name in ("heading_sigma", "odometry_heading_sigma"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 <= value < float("inf")):
                raise ConfigError(f"{name} must be a finite number >= 0 [rad], got {value!r}")
        if self.odometry_heading_sigma == 0.0:
            raise ConfigError(
                "odometry_heading_sigma must be > 0 (hold the heading with heading_sigma)"
            )

    def resolved(self, model: Model) -> GtsamConfig:
        """This config with `optimizer` filled in for ``model``.

        Raises
        ------
        ConfigError
            If the optimizer does not apply to the model (``direct`` on bearing-range).
        """
        if model not in MODELS:
            raise ConfigError(f"unknown model {model!r}; expected one of {', '.join(MODELS)}")
        optimizer = self.optimizer or DEFAULT_OPTIMIZER[model]
        if optimizer == "direct" and model != "linear":
            raise ConfigError(
                f"optimizer 'direct' solves the linear model only; use gn, lm or dogleg for {model}"
            )
        return replace(self, optimizer=optimizer)

    @property
    def label(self) -> str:
        """``optimizer/ordering/linear_solver``, e.g. ``gn/colamd/multifrontal_cholesky``
        (``default/…`` while `optimizer` is None); used as `Result.method`."""
        return f"{self.optimizer or 'default'}/{self.ordering}/{self.linear_solver}"

    @property
    def run_id(self) -> RunId:
        """The typed identity of a run with this configuration (`Result.run`); its method
        is `label`. Resolve the configuration first (`resolved`): an unset optimizer is
        ``direct`` for the linear model and ``gn`` otherwise."""
        if self.optimizer is None:
            raise ValueError("resolve the GTSAM configuration for a model before running it")
        return RunId("gtsam", self.linear_solver, self.optimizer, self.ordering)


def configurations(model: Model, **overrides: object) -> tuple[GtsamConfig, ...]:
    """Every optimizer × ordering × linear-solver configuration that applies to ``model``.

    Parameters
    ----------
    model : {'linear', 'bearing_range'}
        ``direct`` is included for the linear model only.
    **overrides
        Other `GtsamConfig` fields shared by all (e.g. ``prior='odom'``).

    Returns
    -------
    tuple of GtsamConfig
        Resolved (no None optimizer), in a fixed order: optimizer, then ordering, then
        linear solver; 48 for the linear model, 36 for bearing-range.
    """
    if model not in MODELS:
        raise ConfigError(f"unknown model {model!r}; expected one of {', '.join(MODELS)}")
    optimizers = [o for o in OPTIMIZERS if o != "direct" or model == "linear"]
    return tuple(
        GtsamConfig(optimizer=o, ordering=r, linear_solver=s, **overrides)  # type: ignore[arg-type]
        for o in optimizers
        for r in ORDERINGS
        for s in LINEAR_SOLVERS
    )


def _choice(name: str, value: object, choices: tuple[str, ...], allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if value not in choices:
        raise ConfigError(f"{name} must be one of {', '.join(choices)}; got {value!r}")


def assert_never(value: NoReturn) -> NoReturn:
    """Exhaustiveness check of a `Literal` dispatch (``typing.assert_never`` is 3.11+)."""
    raise AssertionError(f"unhandled choice {value!r}")
