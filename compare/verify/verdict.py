"""The verdict on an estimate: optimal, stationary elsewhere, or not converged, by the
agreement rule's own rows (`compare.checks.agreement.rule_rows`) with one more resolution
term for the judged side, the file's rounding ``rho``.

The estimate ``e`` and the reference optimum ``o`` are judged in one exact cost
(`compare.problem.Problem`); ``λ`` is each one's decrement, ``tau`` the resolution of chi2
at it (`compare.checks.optimality`), ``rho`` what the file's rounding of ``e`` explains
(`compare.verify.optimality.file_rounding`, 0 for all practical purposes at full double
precision), ``s = ||A_o (e ⊖ o)||`` their separation::

    optimality             λ_e <= tau_e + rho              one more exact step from e lowers
                                                           chi2 by no more than the arithmetic
                                                           and the file's digits resolve
    reference optimality   λ_o <= tau_o                    printed; beyond it the reference is
                                                           named as the agreement rule names it
                                                           (its figure shown) and widens the
                                                           separation row by λ_o
    separation             s <= λ_e + λ_o + tau_o + rho    one optimum between them (near it
                                                           ||A (x - x*)|| ~= λ(x), triangle
                                                           inequality); a rounded optimum lies
                                                           within rho of it
    cost                   |chi2_e - chi2_o|  vs  2 λ_o s + s² + eps_e + eps_o
                                                           shown, not judged: the quadratic
                                                           model's prediction, tight to second
                                                           order (it leaves out the residual's
                                                           curvature δᵀ(sum_i r_i ∇²r_i)δ, a
                                                           second-order term like s²); a
                                                           rounded optimum meets it with
                                                           equality, so it cannot decide

    not converged          the optimality row fails (or no decrement could be computed)
    stationary elsewhere   it holds, but the separation row fails: a different local minimum
                           (or saddle), or a lower one than the reference found
    optimal                otherwise

The reference's own row does not decide the estimate's verdict: a reference off the exact
optimum (GTSAM's Gauss-Newton on w10000, 1.7e-4 σ short because of its approximate Pose2
``LogmapDerivative``) is named, and one that did not converge by its own rule is a FAIL row
the report points to; there is then no optimum to be separated from, so the separation row
is shown, not judged, and the estimate is judged by its own decrement. No figure here was
measured.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal, get_args

from compare.checks.agreement import Judge, rule_rows
from compare.checks.criteria import Criterion, format_criteria, json_float
from compare.checks.optimality import Linearized, Optimality
from compare.problem import Estimate, Problem

Verdict = Literal["optimal", "stationary elsewhere", "not converged"]
"""What `Rule.verdict` decides."""

VERDICTS: tuple[str, ...] = get_args(Verdict)


@dataclass(frozen=True)
class Rule:
    """The rule's rows on one estimate and what each tolerance was derived from."""

    estimate: Optimality
    """The estimate's decrement and resolution in the exact cost."""
    optimum: Optimality
    """The reference optimum's."""
    separation: float
    """``s = ||A_o (e ⊖ o)||`` [σ], the optimum brought into the estimate's gauge."""
    file_rounding: float
    """``rho`` [σ]: the decrement and separation the file's rounding explains."""
    reference_converged: bool = True
    """Whether the reference's solver converged by its own rule."""

    @property
    def has_optimum(self) -> bool:
        """Whether the reference is an optimum to measure the separation from: at the exact
        optimum, or converged by its own rule (if neither, the estimate is judged by its own
        decrement alone)."""
        return self.optimum.optimal or self.reference_converged

    @property
    def optimality_tolerance(self) -> float:
        """``tau_e + rho`` [σ]."""
        return self._row("optimality").tolerance

    @property
    def separation_tolerance(self) -> float:
        """``λ_e + λ_o + tau_o + rho`` [σ]."""
        return self._row("separation").tolerance

    @property
    def cost_tolerance(self) -> float:
        """``2 λ_o s + s² + eps_e + eps_o`` (chi2 units): the cost row's prediction."""
        return self._row("cost").tolerance

    @property
    def criteria(self) -> tuple[Criterion, ...]:
        """``optimality``, ``reference optimality``, ``separation`` (judged), ``cost``
        (shown): the agreement rule's rows (`compare.checks.agreement.rule_rows`) with the
        file's rounding as the estimate's extra resolution; without an optimum to be
        separated from, the separation is shown, not judged."""
        rows = rule_rows(
            self.estimate,
            self.optimum,
            self.separation,
            self.reference_converged,
            rounding=self.file_rounding,
        )
        if self.has_optimum:
            return rows
        why = (
            "; not judged: the reference did not converge, so there is no optimum to be "
            "separated from"
        )
        return tuple(
            replace(c, judged=False, detail=c.detail + why) if c.name == "separation" else c
            for c in rows
        )

    def _row(self, name: str) -> Criterion:
        return next(c for c in self.criteria if c.name == name)

    @property
    def verdict(self) -> Verdict:
        """The verdict (module docstring)."""
        rows = {c.name: c for c in self.criteria}
        if not rows["optimality"].passed:
            return "not converged"
        if not rows["separation"].passed:
            return "stationary elsewhere"
        return "optimal"

    def table(self) -> list[str]:
        """The rows as table lines (`compare.checks.criteria.format_criteria`)."""
        return format_criteria(self.criteria)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form: the rows and the figures behind them."""
        return {
            "decrement": json_float(self.estimate.decrement),
            "resolution": json_float(self.estimate.resolution),
            "file_rounding": json_float(self.file_rounding),
            "optimality_tolerance": json_float(self.optimality_tolerance),
            "separation": json_float(self.separation),
            "separation_tolerance": json_float(self.separation_tolerance),
            "optimum_decrement": json_float(self.optimum.decrement),
            "optimum_resolution": json_float(self.optimum.resolution),
            "estimate": self.estimate.to_json_dict(),
            "optimum": self.optimum.to_json_dict(),
            "criteria": [c.to_json_dict() for c in self.criteria],
        }


def judged(
    problem: Problem,
    estimate: Estimate,
    optimum: Estimate,
    file_rounding: Callable[[Linearized], float],
    reference_converged: bool = True,
) -> tuple[Linearized, Rule]:
    """Both sides linearized once each (one factorization each, `compare.checks.agreement.
    Judge`), their separation, and the `Rule`; ``file_rounding`` gives ``rho`` from the
    estimate's exact system. ``optimum`` must be in the estimate's gauge (a fixed pose 0 at
    the estimate's own)."""
    judge = Judge(problem)
    le, lo = judge.linearized(estimate), judge.linearized(optimum)
    s = judge.separation(le, lo)
    rule = Rule(le.optimality, lo.optimality, s, file_rounding(le), reference_converged)
    return le, rule
