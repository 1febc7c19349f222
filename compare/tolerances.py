"""What is left of the measured thresholds: the `Tolerances` record.

Estimates are no longer judged by a tolerance here: agreement, optimality and the cost are
judged by the rule derived from the problem and the arithmetic (`compare.checks.optimality`,
`compare.checks.agreement`, docs/agreement.md), the same for the course model and every
pose graph. The fields below are the per-factor linearization, per-iteration cost and
marginal thresholds of the checks that have not moved to that rule yet.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

COST_FLOOR = 1.0
"""Costs below this are compared absolutely in the relative chi2 figure shown for people,
``|ca - cb| / max(|ca|, |cb|, COST_FLOOR)``: one unit of chi2 is one whitened measurement
at one standard deviation."""


@dataclass(frozen=True)
class Tolerances:
    """The thresholds of the linearization, per-iteration and marginal checks.

    Relative, dimensionless. Override them in ``pyproject.toml``
    (``[tool.slam-xcheck.tolerances]``) or on the command line (``--tol marginal_rel=1e-5``);
    see `compare.config.load_tolerances`.
    """

    linearization_rel: float = 1e-9
    """Largest allowed difference between one factor's information blocks AᵢᵀAᵢ, Aᵢᵀbᵢ from
    the two backends, relative to the factor's own scale (see `compare.checks.linearization`).
    Measured ≤ 1.4e-14: the blocks are invariant to the whitening square root, so only
    rounding separates them. 1e-9 allows for the bearing Jacobian's 1/r² at short range
    and is 1e7 below a sign or index fault (relative error ~1)."""

    iteration_cost_rel: float = 1e-6
    """Largest allowed relative difference (with `COST_FLOOR`) of the cost after each
    Gauss-Newton iteration when both runs start from the same point. Early iterates are far
    from the optimum where the cost is not flat, so rounding in the step shows at first
    order: measured ≤ 3.1e-9 (``sim_bearing_range``, GTSAM with METIS), start costs ≤ 2e-16.
    1e-6 is 300x that and still separates a fault, which changes the first iteration's
    cost by percent."""

    marginal_rel: float = 1e-6
    """Largest allowed difference between the 2×2 marginal covariance blocks of the two
    backends, relative to the largest entry of that block. The blocks carry the
    poorly-determined gauge (with the unit prior every variable's marginal is ~1 m² plus its
    local uncertainty), so rounding is amplified by cond(AᵀA): measured ≤ 1.4e-10 on the
    course files and 7.6e-9 on ``sim_linear_loop``. 1e-6 is 130x the worst; a covariance
    fault changes the local part by ≥ 1e-4 relative."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"tolerance {f.name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"tolerance {f.name} must be finite and >= 0, got {value!r}")
            object.__setattr__(self, f.name, float(value))

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The field names, in declaration order (the keys accepted in configs)."""
        return tuple(f.name for f in fields(cls))

    def with_overrides(self, overrides: dict[str, float]) -> Tolerances:
        """A copy with some fields replaced; unknown names raise ``ValueError``."""
        unknown = sorted(set(overrides) - set(self.names()))
        if unknown:
            raise ValueError(
                f"unknown tolerance {', '.join(unknown)}; known: {', '.join(self.names())}"
            )
        return replace(self, **overrides)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form, one key per field."""
        return asdict(self)
