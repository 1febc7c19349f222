"""The result of ``verify``: figures, the rule's rows, differences, verdict; as text and as
JSON."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from native.pose_graph.trajectory_metrics import ErrorStats, TrajectoryErrors

from .differences import Differences
from .optimality import FirstOrder
from .verdict import Rule, Verdict


@dataclass(frozen=True)
class Precision:
    """What the estimate file holds, and the decrement its rounding explains."""

    significant_digits: int | None
    """Most significant digits of any value; None for a binary file (full double)."""
    full_precision: bool
    """Whether the values are doubles as they were."""
    rounding: float
    """``rho = || |A| q ||`` [σ]: the largest decrement and separation from the optimum that
    rounding the optimum to the file's digits can produce (`compare.verify.optimality`)."""

    def text(self) -> str:
        """One line for the report."""
        if self.full_precision:
            return (
                f"estimate holds full double precision (its rounding explains ρ = "
                f"{self.rounding:.2e} σ)"
            )
        return (
            f"estimate holds {self.significant_digits} significant digits: rounding to them "
            f"moves the decrement and the separation by at most ρ = || |A| q || = "
            f"{self.rounding:.3g} σ; optimal is judged against that precision"
        )


@dataclass(frozen=True)
class VerifyReport:
    """An estimate judged against the optimum of the same problem (`compare.verify`)."""

    problem: str
    """Problem name (file stem)."""
    estimate: str
    """Where the estimate came from (a path, or ``arrays``)."""
    model: str
    """``pose_graph``, ``linear`` or ``bearing_range``."""
    convention: str
    """Residual convention of the relative-pose factors: ``gtsam`` or ``g2o`` (course: its
    prior weight)."""
    optimum: str
    """The run that found the optimum, e.g. ``gtsam:gn/colamd/multifrontal_cholesky``."""
    reference_converged: bool
    """Whether the optimum's solver converged (if not, the notes say why, and a verdict is
    relative to an unconverged reference)."""
    chi2_estimate: float
    """chi2 at the estimate (gauge-free: measurement factors only for a pose graph)."""
    chi2_optimum: float
    """chi2 at the optimum, by the same function."""
    first_order: FirstOrder
    """Decrement, gradient and predicted decrease at the estimate."""
    precision: Precision
    """What the file holds."""
    rule: Rule
    """The rule's rows and the verdict they give (`compare.verify.verdict`)."""
    differences: Differences
    """Per-variable differences from the optimum."""
    notes: tuple[str, ...] = ()
    """Remarks (how the optimum was found, the convention)."""
    timings: Mapping[str, float] = field(default_factory=dict)
    """Seconds: ``read``, ``optimum``, ``analysis``, ``total``."""
    trajectory: TrajectoryErrors | None = None
    """ATE/RPE against ground truth, when asked for."""

    @property
    def verdict(self) -> Verdict:
        """The rule's verdict."""
        return self.rule.verdict

    @property
    def optimal(self) -> bool:
        """Whether the verdict is optimal."""
        return self.verdict == "optimal"

    @property
    def gap(self) -> float:
        """``chi2_estimate - chi2_optimum``."""
        return self.chi2_estimate - self.chi2_optimum

    @property
    def relative_gap(self) -> float:
        """`gap` over ``max(chi2_optimum, 1)``."""
        return self.gap / max(abs(self.chi2_optimum), 1.0)

    def verdict_line(self) -> str:
        """``verdict: not converged: one more Gauss-Newton step would lower chi2 by 12.3``."""
        fo, rule = self.first_order, self.rule
        lam, allowed = fo.decrement, rule.optimality_tolerance
        if self.verdict == "optimal":
            why = (
                f"λ {lam:.2e} σ <= τ + ρ = {allowed:.2e} σ, {rule.separation:.2e} σ from the "
                f"optimum (allowed {rule.separation_tolerance:.2e} σ)"
            )
        elif self.verdict == "not converged":
            why = (
                f"one more Gauss-Newton step would lower chi2 by {fo.predicted_decrease:.6g} "
                f"(λ {lam:.3g} σ > τ + ρ = {allowed:.3g} σ)"
                if fo.note is None
                else fo.note
            )
        else:
            kind = (
                "a different local minimum"
                if self.gap > 0
                else "a lower minimum than the reference found"
            )
            why = (
                f"gradient ~ 0 (λ {lam:.3g} σ <= {allowed:.3g} σ) but {rule.separation:.3g} σ "
                f"from the optimum (allowed {rule.separation_tolerance:.3g} σ), chi2 "
                f"{abs(self.gap):.6g} {'above' if self.gap > 0 else 'below'} the optimum's: "
                f"{kind}"
            )
        if not self.reference_converged:
            why += " (the reference solver did not converge: see the notes)"
        return f"verdict: {self.verdict}: {why}"

    def pretty_str(self) -> str:
        """The report as text (what ``slam-xcheck verify`` prints)."""
        fo = self.first_order
        d = self.differences
        lines = [
            f"{self.problem} ({self.model}), estimate {self.estimate}, "
            f"convention {self.convention}",
            f"  optimum: {self.optimum}",
            f"  chi2 at the estimate {self.chi2_estimate:.10g}, at the optimum "
            f"{self.chi2_optimum:.10g}, gap {self.gap:.3g} (relative {self.relative_gap:.3g})",
            f"  at the estimate: gradient norm {fo.gradient_norm:.3g}, decrement λ "
            f"{fo.decrement:.3g} σ, predicted decrease {fo.predicted_decrease:.3g}",
            f"  {self.precision.text()}",
            f"  differences after aligning ({d.align}): poses up to {d.max_position:.3g} m"
            + ("" if self.model != "pose_graph" else f", {d.max_heading:.3g} rad")
            + f"; landmarks up to {d.max_landmark:.3g} m",
            "  worst: " + ("; ".join(w.text() for w in d.worst) or "none"),
            *self.rule.table(),
        ]
        lines += [f"  note: {n}" for n in self.notes]
        if fo.note:
            lines.append(f"  note: {fo.note}")
        if self.trajectory is not None:
            lines.append(trajectory_table(self.trajectory))
        lines.append(self.verdict_line())
        return "\n".join(lines)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form (the ``--json`` document)."""
        fo = self.first_order
        return {
            "problem": self.problem,
            "estimate": self.estimate,
            "model": self.model,
            "convention": self.convention,
            "optimum": self.optimum,
            "reference_converged": self.reference_converged,
            "verdict": self.verdict,
            "chi2_estimate": self.chi2_estimate,
            "chi2_optimum": self.chi2_optimum,
            "gap": self.gap,
            "relative_gap": self.relative_gap,
            "gradient_norm": fo.gradient_norm,
            "predicted_decrease": fo.predicted_decrease,
            "rule": self.rule.to_json_dict(),
            "precision": {
                "significant_digits": self.precision.significant_digits,
                "full_precision": self.precision.full_precision,
                "rounding": self.precision.rounding,
            },
            "differences": self.differences.to_json_dict(),
            "notes": list(self.notes) + ([fo.note] if fo.note else []),
            "timings": dict(self.timings),
            "trajectory": None if self.trajectory is None else trajectory_json(self.trajectory),
        }


STAT_NAMES = ("rmse", "mean", "median", "std", "min", "max")
"""Statistics in evo's order of ``evo_ape``'s output."""


def trajectory_table(errors: TrajectoryErrors) -> str:
    """ATE and RPE as a table, one row per metric (evo's statistics)."""
    rows = [
        ("ATE translation [m]", errors.ate_translation),
        ("ATE rotation [rad]", errors.ate_rotation),
        (f"RPE translation [m], delta {errors.delta}", errors.rpe_translation),
        (f"RPE rotation [rad], delta {errors.delta}", errors.rpe_rotation),
    ]
    width = max(len(name) for name, _ in rows)
    head = f"  {'ground truth':<{width}}  " + "  ".join(f"{s:>10}" for s in STAT_NAMES) + "       n"
    body = [
        f"  {name:<{width}}  "
        + "  ".join(f"{getattr(st, s):10.4g}" for s in STAT_NAMES)
        + f"  {st.n:6d}"
        for name, st in rows
    ]
    return "\n".join([head, *body])


def _stats_json(stats: ErrorStats) -> dict[str, float]:
    return {s: getattr(stats, s) for s in (*STAT_NAMES, "n")}


def trajectory_json(errors: TrajectoryErrors) -> dict[str, Any]:
    """Plain-JSON form of `TrajectoryErrors`."""
    return {
        "ate_translation": _stats_json(errors.ate_translation),
        "ate_rotation": _stats_json(errors.ate_rotation),
        "rpe_translation": _stats_json(errors.rpe_translation),
        "rpe_rotation": _stats_json(errors.rpe_rotation),
        "delta": errors.delta,
    }
