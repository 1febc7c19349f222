"""The course's pipeline with the student's functions (the replica), against GTSAM's optimum.

Not the verdict on the student's scripts: `compare.homework.checks.scripts` runs their own
``linear.py``/``nonlinear.py`` and uses these only when a script cannot be run as one (and,
for ``nonlinear.py``, as a diagnosis of a wrong result; docs/homework-rules.md, R1).

* Linear files: ``A, b = create_linear_system(...)`` then ``x, _ = solve(A, b, method)``
  (the ``solve`` that ``linear.py`` imports) for each method.
* Bearing-range files: the course's Gauss-Newton loop (`worker.Worker.op_gauss_newton`:
  ``init_states``, ``vectorize_state``, then ``iterations`` times ``create_linear_system`` and
  ``solve``, ``x = x + dx``) for each method.

The final state is compared with `compare.checks.agreement.agree` (shape, offset, cost).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np

from native.schema.dataset import Result, RunId

from ..card import CheckLine
from ..figures import Figures
from ..reference import Reference
from ..sandbox.runner import Stash, Worker
from .common import call_failure, fmt, linear_system_args, stand_in_remarks
from .linear import Built
from .script_globals import ScriptGlobals, supplied_label
from .solvers import agreement_line
from .substitution import reference_names


def _figure(figures: Figures, ref: Reference, x: np.ndarray, method: str, key: str):
    if not figures.enabled or not np.all(np.isfinite(x)):
        return ()
    d = ref.dataset
    traj, lms = d.layout.split(x)
    student = Result(RunId("external", f"student {method}"), d.model, traj, lms, ref.cost(x))
    return figures.estimate(d, [student, ref.solution], key)


def called(function: str, calls: Sequence[str]) -> bool:
    """Whether a card line's function (``solvers.solve_qr``, ``utils.a / b``) is among the
    traced ``calls``."""
    module = function.split(".", 1)[0]
    parts = [p.strip() for p in function.split("/")]
    return any((p if "." in p else f"{module}.{p}") in calls for p in parts)


def _suspects(line: CheckLine, failing: Sequence[str], calls: Sequence[str]) -> CheckLine:
    """The line with its traced calls and, when it failed, the failing functions it called
    (all failing functions when nothing was traced) as its likely causes."""
    line = replace(line, calls=tuple(calls))
    suspects = [f for f in failing if called(f, calls)] if calls else list(failing)
    if not line.failed or not suspects:
        return line
    line = replace(line, caused_by=tuple(suspects))
    how = "called by this check and failing above" if calls else "failing above"
    return line.with_diagnosis(f"{how}, the likely cause: {', '.join(suspects)}")


def check_linear_end_to_end(
    worker: Worker,
    ref: Reference,
    methods: Sequence[str],
    figures: Figures,
    suspects: Sequence[str] = (),
    script: ScriptGlobals | None = None,
    built: Mapping[str, Built] | None = None,
) -> list[CheckLine]:
    """The linear script: the student's system solved by the student's ``solve``.
    ``suspects``: functions whose own checks failed; a failed line names those it called
    (traced in the worker, `compare.homework.sandbox.child.trace`). ``built``: systems that
    `checks_linear.check_linear_module` already built and kept, by dataset name (reused:
    the student's function runs once per dataset)."""
    d = ref.dataset
    module = "linear"
    info = worker.import_module("linear", ["solve"], fresh=True)
    if info.ok and not info.extra.get("functions", {}).get("solve"):
        module = "solvers"
    kept = (built or {}).get(d.name)
    if kept is not None and kept.restarts == worker.restarts:
        stash, supplied = kept.stash, kept.supplied
        build_calls = ["linear.create_linear_system"]
    else:
        stash = f"e2e:{d.name}"
        out, supplied = (script or ScriptGlobals()).call(
            worker,
            d,
            "linear",
            "create_linear_system",
            *linear_system_args(d),
            keep=stash,
            trace=True,
        )
        build_calls = list(out.extra.get("calls", ()))
        if not out.ok:
            worker.drop(stash)
            return [
                call_failure("linear.py (script)", "A, b = create_linear_system(...)", out, d.name)
            ]
    lines: list[tuple[CheckLine, list[str]]] = []
    for k, method in enumerate(methods):
        check = f"solve(A, b, {method!r}) as {module}.py calls it: x vs GTSAM" + supplied_label(
            supplied
        )
        function = "linear.py (script)"
        out = worker.call(module, "solve", Stash(stash, 0), Stash(stash, 1), method, trace=True)
        calls = list(dict.fromkeys(build_calls + list(out.extra.get("calls", ()))))
        if not out.ok:
            lines.append((call_failure(function, check, out, d.name), calls))
            continue
        x = _state(out.value, d.n_cols)
        if x is None:
            lines.append(
                (
                    CheckLine(
                        function,
                        check,
                        "fail",
                        d.name,
                        f"solve returned {out.types!r}; expected (x of N floats, factor)",
                        category="contract",
                    ),
                    calls,
                )
            )
            continue
        line = agreement_line(function, check, ref, x, method, out.seconds, stand_in_remarks(out))
        if k == 0 or line.failed:
            figs = _figure(figures, ref, x, method, f"{d.name}-linear-{method}")
            line = replace(line, figures=figs)
        lines.append((line, calls))
    worker.drop(stash)
    return [_suspects(line, suspects, calls) for line, calls in lines]


def check_gauss_newton(
    worker: Worker,
    ref: Reference,
    methods: Sequence[str],
    iterations: int,
    figures: Figures,
    suspects: Sequence[str] = (),
    script: ScriptGlobals | None = None,
    substitute: Sequence[str] = (),
) -> list[CheckLine]:
    """The nonlinear script: the course's Gauss-Newton loop with each method.
    ``suspects``: functions whose own checks failed; a failed line names those that the
    loop's first iteration called (traced in the worker). ``substitute``: course functions
    (``nonlinear.create_linear_system``, ...) run as their references in the loop
    (`checks.substitution`)."""
    d = ref.dataset
    arrays = {
        "odom": np.array(d.odom),
        "observations": np.array(d.observations),
        "sigma_odom": np.array(d.sigma_odom),
        "sigma_landmark": np.array(d.sigma_landmark),
    }
    lines: list[CheckLine] = []
    for k, method in enumerate(methods):
        function = "nonlinear.py (script)"
        calls: list[str] = []
        out, supplied = (script or ScriptGlobals()).gauss_newton(
            worker,
            d,
            arrays,
            d.n_poses,
            d.n_landmarks,
            method,
            iterations,
            substitute=reference_names(substitute),
        )
        check = f"Gauss-Newton, {iterations} iterations, {method!r}: x vs GTSAM" + supplied_label(
            supplied
        )
        states = out.value.get("states") if isinstance(out.value, dict) else None
        calls = list(out.extra.get("calls", ()))
        if not out.ok:
            stage = out.extra.get("stage") or ""
            failure = call_failure(function, check, out, d.name, stage)
            lines.append(_suspects(failure, suspects, calls))
            if stage in ("init_states", "vectorize_state"):
                break  # the same for every method
            continue
        if states is None or states.shape[1] != d.n_cols:
            lines.append(
                _suspects(
                    CheckLine(
                        function, check, "fail", d.name, "the loop produced no state of length N"
                    ),
                    suspects,
                    calls,
                )
            )
            continue
        x = states[-1]
        remarks = list(out.extra.get("notes", [])) + stand_in_remarks(out)
        line = agreement_line(function, check, ref, x, method, out.seconds, remarks)
        if line.failed:
            costs = [ref.cost(s) if np.isfinite(s).all() else float("nan") for s in states]
            trace = ", ".join(fmt(c) for c in costs)
            extra = [f"cost per iteration: {trace}"]
            if any(b > a * (1 + 1e-9) for a, b in itertools.pairwise(costs)):
                extra.append(
                    "the cost increases during the loop: the step is not a descent "
                    "direction (a sign or a Jacobian is wrong)"
                )
            line = line.with_diagnosis(*extra)
        if k == 0 or line.failed:
            figs = _figure(figures, ref, x, method, f"{d.name}-gauss-newton-{method}")
            line = replace(line, figures=figs)
        lines.append(_suspects(line, suspects, calls))
    return lines


def _state(value: object, n: int) -> np.ndarray | None:
    x = value[0] if isinstance(value, tuple) and value else value
    try:
        arr = np.asarray(x, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return None
    return arr if arr.size == n else None
