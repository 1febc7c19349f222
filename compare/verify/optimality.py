"""First-order optimality of an estimate, and what rounding it to a file's digits explains.

At the estimate the whitened system ``A delta ~= b`` (`native.pose_graph.linearization` or
`native.course.linearization`) gives, with ``chi2 = ||b||^2``::

    gradient            = d chi2 / d delta = -2 A^T b
    Gauss-Newton step   delta = (A^T A)^{-1} A^T b
    predicted decrease  = ||b||^2 - ||b - A delta||^2 = delta^T A^T b      (>= 0)

Rounding each coordinate ``i`` of the optimum by ``u_i`` uniform in ``[-q_i, q_i]`` (``q_i``
half a unit in the file's last place) raises chi2 by ``||A u||^2`` and moves the gradient to
``2 A^T A u``; their expectations::

    E ||A u||^2        = sum_i ||A e_i||^2 q_i^2 / 3
    E ||2 A^T A u||^2  = 4 sum_i ||A^T A e_i||^2 q_i^2 / 3

Near the optimum a Gauss-Newton step undoes ``u``, so the predicted decrease of a rounded
optimum is ``||A u||^2`` as well.

Reference: Nocedal & Wright, *Numerical Optimization* (2nd ed.), eq. (10.23) (the
Gauss-Newton model); the uniform rounding model of Higham, *Accuracy and Stability of
Numerical Algorithms* (2nd ed.), section 2.8.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse

from native.pose_graph.linearization import WhitenedGraph
from native.pose_graph.normal_equations import (
    NormalEquationsSolver,
    normal_equations,
    normal_equations_structure,
)
from native.solvers.registry import SolverUnavailable, solve

STEP_METHODS = ("cholmod", "lu_colamd")
"""Linear solvers of the one Gauss-Newton step, in order of preference (CHOLMOD when
scikit-sparse is installed, SuperLU otherwise)."""


@dataclass(frozen=True)
class FirstOrder:
    """First-order quantities at one estimate."""

    chi2: float
    """``||b||^2`` at the estimate (dimensionless)."""
    gradient_norm: float
    """``||2 A^T b||`` (per unit of the tangent coordinates: 1/m, 1/rad)."""
    predicted_decrease: float
    """chi2 decrease one Gauss-Newton step from the estimate predicts; NaN when the step
    could not be solved (then a note says why)."""
    step_norm: float
    """``||delta||`` of that step [m, rad mixed]."""
    rounding_chi2: float
    """Expected chi2 increase from the file's rounding alone (module docstring)."""
    rounding_gradient: float
    """Expected gradient norm from the rounding alone, ``sqrt(E ||2 A^T A u||^2)``."""
    note: str | None = None
    """Why the step is missing, if it is."""


def first_order(A: scipy.sparse.csr_array, b: np.ndarray, rounding: np.ndarray) -> FirstOrder:
    """`FirstOrder` of the system ``A (M, N)``, ``b (M,)`` with per-column rounding ``(N,)``
    (the course model: its systems are small)."""
    assert A.shape == (b.shape[0], rounding.shape[0]), (A.shape, b.shape, rounding.shape)
    A_csc = scipy.sparse.csc_array(A)
    normal = scipy.sparse.csc_array(A_csc.T @ A_csc)
    delta, note = _step(lambda method: solve(A, b, method).x)
    return from_normal_equations(float(b @ b), normal, A.T @ b, delta, rounding, note)


def pose_graph_first_order(
    wg: WhitenedGraph, poses: np.ndarray, landmarks: np.ndarray, rounding: np.ndarray
) -> FirstOrder:
    """`FirstOrder` of a pose graph at ``(poses (n, 3), landmarks (m, 2))`` from its normal
    equations assembled on their fixed structure (`native.pose_graph.normal_equations`, as
    the native solver's steps: ``A`` itself is never formed); ``rounding`` (wg.n_cols,)."""
    structure = normal_equations_structure(wg)
    system = normal_equations(wg, structure, poses, landmarks)
    delta, note = _step(lambda method: NormalEquationsSolver(structure, method).solve(system))
    normal = structure.full(system.data)
    return from_normal_equations(system.cost, normal, system.Atb, delta, rounding, note)


def from_normal_equations(
    chi2: float,
    normal: scipy.sparse.csc_array,
    Atb: np.ndarray,
    delta: np.ndarray | None,
    rounding: np.ndarray,
    note: str | None = None,
) -> FirstOrder:
    """`FirstOrder` from ``chi2``, ``A^T A`` (N, N, both triangles), ``A^T b`` (N,), the
    Gauss-Newton step (N,) or None, and the rounding of each unknown (N,)."""
    assert normal.shape == (Atb.shape[0],) * 2 == (rounding.shape[0],) * 2, normal.shape
    q2 = np.asarray(rounding, dtype=float) ** 2 / 3.0
    column_norms2 = normal.diagonal()  # ||A e_i||^2
    normal_norms2 = np.asarray(normal.multiply(normal).sum(axis=0)).reshape(-1)
    return FirstOrder(
        chi2=chi2,
        gradient_norm=2.0 * float(np.linalg.norm(Atb)),
        predicted_decrease=float(delta @ Atb) if delta is not None else math.nan,
        step_norm=float(np.linalg.norm(delta)) if delta is not None else math.nan,
        rounding_chi2=float(column_norms2 @ q2),
        rounding_gradient=2.0 * math.sqrt(float(normal_norms2 @ q2)),
        note=note,
    )


def _step(solve_with: Callable[[str], np.ndarray]) -> tuple[np.ndarray | None, str | None]:
    """The Gauss-Newton step by the first available method of `STEP_METHODS`, or None and
    the reason (a system not positive definite in double precision)."""
    for method in STEP_METHODS:
        try:
            return solve_with(method), None
        except SolverUnavailable:
            continue
        except (np.linalg.LinAlgError, RuntimeError, ValueError) as exc:
            return None, f"no Gauss-Newton step at the estimate ({' '.join(str(exc).split())})"
    return None, "no Gauss-Newton step: no sparse solver available"
