"""Causes first, by substitution: a caller judged again with the reference callees.

The course API's call graph is known (`CALLEES`): the Jacobian and the other helpers of
``nonlinear.py`` feed ``create_linear_system``, which feeds the solver loop, which is what
the script runs. When a function fails and a function it calls fails too, the caller's
check runs again in the sandbox with the course's reference version of each failing
callee in its place (`compare.homework.sandbox.child.course`, ``substitute`` of a call).
`settle` then decides each of the caller's failed lines:

* it passes with the references in place: the failure is **inherited** — the line names
  the callees (`CheckLine.caused_by`) and counts under their root cause, never as one of
  its own;
* it still fails: the caller has a mistake **of its own**, diagnosed on the run with the
  reference callees (so a wrong Jacobian cannot confuse the hypotheses); when the two runs
  differ it also **inherits** the callees' mistake (`CheckLine.inherits`), and the card
  says both.

A student's caller that does not call the failing callee is not changed by the
substitution: its failure is its own, as it should be.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

from ..card import CheckLine

CALLEES: dict[str, tuple[str, ...]] = {
    "nonlinear.create_linear_system": (
        "nonlinear.warp2pi",
        "nonlinear.odometry_estimation",
        "nonlinear.bearing_range_estimation",
        "nonlinear.compute_meas_obs_jacobian",
    ),
    "nonlinear.py (script)": (
        "nonlinear.init_states",
        "nonlinear.create_linear_system",
        "solvers.solve",
    ),
}
"""The course API's call graph: each caller and the course functions it calls, in the
order they run (Jacobians → linear system → solver loop → script)."""


def failing_callees(caller: str, lines: Sequence[CheckLine]) -> tuple[str, ...]:
    """The callees of ``caller`` (`CALLEES`) with a failed line among ``lines``."""
    failed = {line.function for line in lines if line.failed}
    return tuple(f for f in CALLEES.get(caller, ()) if f in failed)


def reference_names(functions: Sequence[str]) -> tuple[str, ...]:
    """The names the child's reference functions go by (``module.name`` → ``name``)."""
    return tuple(f.rsplit(".", 1)[-1] for f in functions)


def _names(functions: Sequence[str]) -> str:
    return ", ".join(functions)


def settle(
    own: Sequence[CheckLine], again: Sequence[CheckLine] | None, callees: Sequence[str]
) -> list[CheckLine]:
    """The caller's ``own`` lines decided by ``again``, the same checks run with the
    reference ``callees`` in place (None: it could not be run again; ``own`` unchanged).

    Lines pair by position and check name; a failed line whose pair passes is inherited,
    one whose pair fails is the caller's own (diagnosed by the pair), and also inherits
    when the two runs' figures differ.
    """
    if again is None or not callees or len(again) != len(own):
        return list(own)
    out = []
    for mine, ref in zip(own, again, strict=True):
        if not mine.failed or mine.check != ref.check:
            out.append(mine)
        elif not ref.failed:
            note = (
                f"passes with the reference {_names(callees)} in place of the student's: "
                f"inherited from {_names(callees)}, not a mistake of its own"
            )
            out.append(replace(mine, diagnosis=(note,), caused_by=tuple(callees)))
        elif ref.detail == mine.detail and ref.diagnosis:
            out.append(replace(mine, diagnosis=ref.diagnosis))
        else:
            note = (
                f"fails on its own (diagnosed with the reference {_names(callees)} in place: "
                f"{ref.detail}) and also inherits the mistake of {_names(callees)}"
            )
            out.append(replace(mine, diagnosis=(*ref.diagnosis, note), inherits=tuple(callees)))
    return out
