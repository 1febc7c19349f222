"""`Tolerances`: the record the checks' signatures take — now without a field.

Every tolerance of the checker is derived from the problem and the arithmetic, none measured
on a machine (docs/agreement.md): agreement, optimality and costs (`compare.checks.optimality`,
`compare.checks.agreement`), each factor's linearization (`compare.checks.factor_linearization`),
the per-iteration steps and the marginals (`compare.checks.solve_bounds`), GTSAM's reading of a
file (`compare.checks.pose_graph`). There is nothing left to override: a ``--tol`` or a
``[tool.slam-xcheck.tolerances]`` key is refused in one line naming it (`compare.config`), so
that an old configuration never silently changes nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

COST_FLOOR = 1.0
"""Costs below this are compared absolutely in the relative chi2 figure shown for people,
``|ca - cb| / max(|ca|, |cb|, COST_FLOOR)``: one unit of chi2 is one whitened measurement
at one standard deviation."""

DERIVED = (
    "every tolerance is derived from the problem and the arithmetic (docs/agreement.md): "
    "there is nothing to override"
)
"""Why an override is refused."""


@dataclass(frozen=True)
class Tolerances:
    """No field: every check derives its own tolerance (module docstring)."""

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The names accepted in configs: none."""
        return ()

    def with_overrides(self, overrides: dict[str, float]) -> Tolerances:
        """``self`` when ``overrides`` is empty; any name raises ``ValueError``."""
        if overrides:
            raise ValueError(f"unknown tolerance {', '.join(sorted(overrides))}: {DERIVED}")
        return self

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form: empty."""
        return {}
