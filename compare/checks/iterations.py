"""Iteration-by-iteration check of two Gauss-Newton runs started from the same state.

Both runs record the cost at the start and after every iteration (`Result.trace`)::

    c_k     = cost after iteration k,   c_0 = cost at the common initial state
    e_k     = |c_k^a - c_k^b| / max(|c_k^a|, |c_k^b|, COST_FLOOR)
    pass    e_0 <= iteration_cost_rel   and   e_k <= iteration_cost_rel  for every k
            both runs have (k = 1 .. min(n_a, n_b))

Gauss-Newton is deterministic, so two correct implementations take the same steps up to
rounding; the first ``k`` with ``e_k`` beyond tolerance is where they part (``k = 0``: the
two do not even agree on the cost function or the starting point). Iterations past the
shorter run are listed but not judged: the stopping rules of the two backends differ.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from native.schema.dataset import Result

from ..tolerances import Tolerances
from .agreement import Check, Criterion, json_float, relative_cost_difference


@dataclass(frozen=True)
class IterationCheck(Check):
    """Cost after each iteration of two runs, and where they part."""

    a_label: str
    """Label of the first run (``native:gn/lu_colamd``)."""
    b_label: str
    """Label of the reference run (``gtsam:gn/colamd/multifrontal_cholesky``)."""
    costs_a: tuple[float, ...]
    """Cost at the start, then after each iteration, of the first run."""
    costs_b: tuple[float, ...]
    """The same for the reference run."""
    relative: tuple[float, ...]
    """``e_k`` for ``k = 0 .. min(n_a, n_b)`` (0 is the starting point)."""
    first_divergence: int | None
    """The first ``k`` with ``e_k`` beyond tolerance (0 = the start), None if none."""
    criteria: tuple[Criterion, ...]
    """Start cost, iteration costs."""

    def pretty_str(self) -> str:
        """Criteria, then one line per iteration with both costs."""
        lines = self._header(f"DISAGREE from iteration {self.first_divergence}", "iterations")
        n = max(len(self.costs_a), len(self.costs_b))
        for k in range(n):
            ca = f"{self.costs_a[k]:.12g}" if k < len(self.costs_a) else "-"
            cb = f"{self.costs_b[k]:.12g}" if k < len(self.costs_b) else "-"
            rel = f"{self.relative[k]:.2e}" if k < len(self.relative) else "not judged"
            mark = "  <- first divergence" if k == self.first_divergence else ""
            lines.append(f"    iteration {k:2d}: {ca:>20s} {cb:>20s}  {rel}{mark}")
        return "\n".join(lines)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            **self._json_head(),
            "costs_a": [json_float(c) for c in self.costs_a],
            "costs_b": [json_float(c) for c in self.costs_b],
            "relative": [json_float(e) for e in self.relative],
            "first_divergence": self.first_divergence,
        }


def cost_history(result: Result) -> tuple[float, ...]:
    """Cost at the start, then after each iteration, from ``result.trace``.

    Raises
    ------
    ValueError
        When the result has no trace (a direct linear solve).
    """
    if not result.trace:
        raise ValueError(f"{result.label} has no iteration trace (a direct solve?)")
    return (float(result.trace[0].cost_before), *(float(r.cost_after) for r in result.trace))


def compare_iterations(a: Result, b: Result, tol: Tolerances | None = None) -> IterationCheck:
    """Compare the cost histories of two iterative runs from the same initial state.

    Parameters
    ----------
    a, b : native.schema.dataset.Result
        Runs with a trace (native `gauss_newton`, GTSAM ``gn``); ``b`` is the reference.
    tol : Tolerances, optional
        Uses ``iteration_cost_rel``.

    Returns
    -------
    IterationCheck
    """
    tol = Tolerances() if tol is None else tol
    limit = tol.iteration_cost_rel
    costs_a, costs_b = cost_history(a), cost_history(b)
    n = min(len(costs_a), len(costs_b))
    rel = np.array([relative_cost_difference(costs_a[k], costs_b[k]) for k in range(n)])
    beyond = np.flatnonzero(~(rel <= limit))
    first = int(beyond[0]) if beyond.size else None
    length_note = f"{len(costs_a) - 1} vs {len(costs_b) - 1} iterations; the first {n - 1} judged"
    steps = rel[1:]
    if steps.size:
        k = (
            int(np.flatnonzero(np.isnan(steps))[0])
            if np.isnan(steps).any()
            else int(steps.argmax())
        )
        where = "all within tolerance" if first is None else f"first beyond tolerance: {first}"
        step_criterion = Criterion(
            "iteration costs",
            float(steps[k]),
            limit,
            "",
            f"relative; worst at iteration {k + 1}; {where}; {length_note}",
        )
    else:
        step_criterion = Criterion("iteration costs", 0.0, limit, "", f"none; {length_note}")
    criteria = (
        Criterion(
            "start cost",
            float(rel[0]),
            limit,
            "",
            f"relative; {costs_a[0]:.10g} vs {costs_b[0]:.10g} (same initial state?)",
        ),
        step_criterion,
    )
    return IterationCheck(
        a_label=a.label,
        b_label=b.label,
        costs_a=costs_a,
        costs_b=costs_b,
        relative=tuple(float(e) for e in rel),
        first_divergence=first,
        criteria=criteria,
    )
