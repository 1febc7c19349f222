"""Types both pipelines produce and `compare` reads: run identity, results, marginals.

A schema module (`slam_gtsam` may import it): no solver math. Run identity is typed
(`RunId`); labels such as ``native:gn/lu_colamd[sigma_inverse]`` are derived from it and
never parsed back.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np

from .layout import StateLayout

Model = Literal["linear", "bearing_range"]
"""Measurement model of a dataset's landmark observations."""

MODELS: tuple[Model, ...] = get_args(Model)

Backend = Literal["native", "gtsam", "external"]
"""Which pipeline produced a result (``external``: a user's own code, e.g. homework)."""

Optimizer = Literal["direct", "gn", "lm", "dogleg"]
"""How a run reached its estimate: one linear solve (``direct``) or an iterative optimizer."""

OPTIMIZERS: tuple[str, ...] = get_args(Optimizer)

FactorKind = Literal["prior", "odometry", "landmark"]
"""Factor types, in the course's measurement order (prior, odometry, observations)."""

FACTOR_KINDS: tuple[FactorKind, ...] = get_args(FactorKind)


@dataclass(frozen=True)
class RunId:
    """Typed identity of one run; its labels are derived, never parsed.

    Examples
    --------
    >>> RunId("native", "lu_colamd").label
    'native:lu_colamd'
    >>> RunId("native", "lu_colamd", optimizer="lm", fault="sigma_inverse").method
    'lm/lu_colamd[sigma_inverse]'
    >>> RunId("gtsam", "multifrontal_cholesky", optimizer="gn", ordering="colamd").method
    'gn/colamd/multifrontal_cholesky'
    """

    backend: Backend
    """Pipeline that produced the run."""
    solver: str
    """Linear solver: a native method (``lu_colamd``), a GTSAM linear solver
    (``multifrontal_cholesky``) or, for ``external`` runs, the user's own name."""
    optimizer: Optimizer | None = None
    """``direct``/``gn``/``lm``/``dogleg``; None for a native direct linear solve (its
    label is the method alone, as the course names it)."""
    ordering: str | None = None
    """Elimination ordering chosen separately from the solver (GTSAM's ``colamd``, ...);
    None where the solver implies it (every native method)."""
    fault: str | None = None
    """Name of the fault injected into the run (`compare.faults`), if any."""

    @property
    def method(self) -> str:
        """``[optimizer/][ordering/]solver[[fault]]``, e.g. ``gn/lu_colamd``."""
        parts = [p for p in (self.optimizer, self.ordering) if p is not None]
        name = "/".join([*parts, self.solver])
        return name if self.fault is None else f"{name}[{self.fault}]"

    @property
    def label(self) -> str:
        """``backend:method``, unique within a comparison."""
        return f"{self.backend}:{self.method}"

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form: every field, plus the derived ``label``."""
        return {
            "backend": self.backend,
            "optimizer": self.optimizer,
            "ordering": self.ordering,
            "solver": self.solver,
            "fault": self.fault,
            "label": self.label,
        }


@dataclass(frozen=True, eq=False)
class MarginalBlocks:
    """2×2 marginal covariance blocks of chosen poses and landmarks, from either pipeline."""

    pose_ids: np.ndarray
    """Pose indices, int64, shape (p,)."""
    poses: np.ndarray
    """Covariance of each pose in `pose_ids`, shape (p, 2, 2) [m²]."""
    landmark_ids: np.ndarray
    """Landmark indices (within the dataset), int64, shape (q,)."""
    landmarks: np.ndarray
    """Covariance of each landmark in `landmark_ids`, shape (q, 2, 2) [m²]."""

    def __post_init__(self) -> None:
        p, q = len(self.pose_ids), len(self.landmark_ids)
        if np.shape(self.poses) != (p, 2, 2) or np.shape(self.landmarks) != (q, 2, 2):
            raise ValueError(
                f"marginal blocks: {p} pose ids with poses {np.shape(self.poses)}, "
                f"{q} landmark ids with landmarks {np.shape(self.landmarks)}"
            )


def marginal_ids(requested: Sequence[int] | np.ndarray | None, n: int, what: str) -> np.ndarray:
    """The variable indices (int64, shape (k,)) whose `MarginalBlocks` are asked for.

    Parameters
    ----------
    requested : array_like of int, optional
        Indices in ``[0, n)``; None means all ``n``.
    n : int
        How many variables of the kind there are.
    what : str
        The kind as the error message names it (``pose``, ``landmark id``, ...).

    Raises
    ------
    ValueError
        An index out of range, named.
    """
    if requested is None:
        return np.arange(n, dtype=np.int64)
    ids = np.asarray(requested, dtype=np.int64).reshape(-1)
    bad = (ids < 0) | (ids >= n)
    if bad.any():
        raise ValueError(f"{what} {int(ids[bad][0])} out of range [0, {n})")
    return ids


@dataclass(frozen=True)
class IterationRecord:
    """One iteration of an iterative solver (Gauss-Newton, LM, Dogleg)."""

    iteration: int
    """1-based iteration number."""
    cost_before: float
    """Cost at the start of the iteration (project convention: Σ‖whitened residual‖²)."""
    cost_after: float
    """Cost at the iterate the solver keeps after this iteration."""
    step_norm: float
    """‖Δx‖₂ of the step taken [m]; NaN where the backend does not expose it."""
    accepted: bool = True
    """False when the step raised the cost and was rejected (LM) or reported (plain GN)."""
    damping: float | None = None
    """Levenberg-Marquardt λ used for the step, if any."""
    timings: Mapping[str, float] = field(default_factory=dict)
    """Seconds per phase of this iteration (e.g. ``linearize``, ``solve``)."""
    trial_cost: float | None = None
    """Cost at the point the step reached, kept or not (None where the solver does not
    record it): for a rejected step, what it would have made the cost."""

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form (NaN becomes None; ``trial_cost`` only where recorded)."""
        out = {
            "iteration": self.iteration,
            "cost_before": _json_float(self.cost_before),
            "cost_after": _json_float(self.cost_after),
            "step_norm": _json_float(self.step_norm),
            "accepted": self.accepted,
            "damping": self.damping,
            "timings": {k: float(v) for k, v in self.timings.items()},
        }
        if self.trial_cost is not None:
            out["trial_cost"] = _json_float(self.trial_cost)
        return out


@dataclass(frozen=True, eq=False)
class Result:
    """An estimate from either pipeline, in one shape so `compare` can set them side by side."""

    run: RunId
    """What produced it: backend, optimizer, linear solver, ordering, injected fault."""
    model: Model
    """Measurement model solved."""
    trajectory: np.ndarray
    """Estimated robot positions, shape (n_poses, 2) [m]."""
    landmarks: np.ndarray
    """Estimated landmark positions, shape (n_landmarks, 2) [m]."""
    cost: float
    """Final cost Σ‖whitened residual‖² (twice GTSAM's ``graph.error``)."""
    iterations: int = 1
    """Linear solves performed (1 for a direct linear solve)."""
    converged: bool = True
    """Whether the stopping rule that ended the run was a convergence test."""
    timings: Mapping[str, float] = field(default_factory=dict)
    """Seconds per phase (``build``, ``factorize``, ``solve``, ``linearize``, ``total``, ...)."""
    trace: tuple[IterationRecord, ...] = ()
    """Per-iteration records of iterative solvers; empty for a direct solve."""
    factor: Any = None
    """Triangular factor used (``U`` of LU or ``R`` of QR) as a scipy sparse matrix, if any."""
    factor_nnz: int | None = None
    """Non-zeros of the factor (also for backends that do not hand the matrix out)."""
    notes: tuple[str, ...] = ()
    """Human-readable remarks (a cost increase, a fallback, a skipped check)."""

    def __post_init__(self) -> None:
        traj = np.asarray(self.trajectory, dtype=float)
        lms = np.asarray(self.landmarks, dtype=float)
        if traj.ndim != 2 or traj.shape[1] != 2:
            raise ValueError(f"trajectory must have shape (n_poses, 2), got {traj.shape}")
        if lms.ndim != 2 or lms.shape[1] != 2:
            raise ValueError(f"landmarks must have shape (n_landmarks, 2), got {lms.shape}")
        object.__setattr__(self, "trajectory", _readonly(traj))
        object.__setattr__(self, "landmarks", _readonly(lms))
        object.__setattr__(self, "timings", dict(self.timings))
        object.__setattr__(self, "trace", tuple(self.trace))
        if self.factor_nnz is None and self.factor is not None and hasattr(self.factor, "nnz"):
            object.__setattr__(self, "factor_nnz", int(self.factor.nnz))

    @property
    def backend(self) -> Backend:
        """Pipeline that produced it (``run.backend``)."""
        return self.run.backend

    @property
    def method(self) -> str:
        """The run's name without its backend (`RunId.method`)."""
        return self.run.method

    @property
    def label(self) -> str:
        """``backend:method``, unique within a comparison (`RunId.label`)."""
        return self.run.label

    @property
    def state(self) -> np.ndarray:
        """The estimate as a state vector (poses, then landmarks), shape (n_cols,)."""
        return StateLayout(len(self.trajectory), len(self.landmarks)).join(
            self.trajectory, self.landmarks
        )

    def to_json_dict(self, *, include_estimate: bool = True) -> dict[str, Any]:
        """Plain-JSON form; field names are documented in docs/commands.md ("JSON output")."""
        out: dict[str, Any] = {
            "backend": self.backend,
            "method": self.method,
            "run": self.run.to_json_dict(),
            "model": self.model,
            "cost": _json_float(self.cost),
            "iterations": self.iterations,
            "converged": self.converged,
            "timings": {k: float(v) for k, v in self.timings.items()},
            "factor_nnz": self.factor_nnz,
            "notes": list(self.notes),
        }
        if self.trace:
            out["trace"] = [r.to_json_dict() for r in self.trace]
        if include_estimate:
            out["trajectory"] = self.trajectory.tolist()
            out["landmarks"] = self.landmarks.tolist()
        return out


def _json_float(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a
