"""End to end, the student's own way: their ``linear.py`` / ``nonlinear.py`` run as scripts.

Each course method the script's ``--method`` offers is one run (`runner.Worker.script`,
`compare.homework.sandbox.child.script`): ``python nonlinear.py DATA --method qr``, headless, in
the sandbox, on the dataset being checked. The state the script hands to its plotting
helper (or leaves in ``x``) is judged against GTSAM's optimum
(`compare.checks.agreement.agree`). Their loop is theirs: a ``solve`` that returns (N, 1)
and a loop that flattens it passes, with a remark that the course's starter loop would not
cope (docs/homework-rules.md, rule R1 and R2).

The course's loop with the student's functions (`end_to_end.check_gauss_newton`, the
replica) never decides a verdict by itself: it runs only when the script cannot be run as
one (nothing plotted, no state left, a parser that refuses every command line tried), and,
as a diagnosis, when the script's own result is wrong.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..card import CheckLine
from ..figures import Figures
from ..reference import Reference
from ..sandbox.runner import CallOutcome, Worker
from .common import call_failure, stand_in_remarks
from .end_to_end import _figure, _suspects, check_gauss_newton, check_linear_end_to_end
from .linear import Built
from .script_globals import ScriptGlobals
from .solvers import METHODS, agreement_line
from .substitution import CALLEES

SCRIPT_NAME_ERROR = (
    "the script itself reaches for a name that neither its module nor its __main__ block "
    "defines (NameError)"
)
"""The diagnosis of a script run that raised ``NameError``."""

PARSER_EXIT = 2
"""Exit status of ``argparse`` when it refuses a command line."""


@dataclass(frozen=True)
class ScriptContext:
    """What a script check needs besides the worker and the dataset."""

    methods: Sequence[str]
    """Course methods to run."""
    iterations: int
    """Iterations of the course's loop (for the fallback replica)."""
    figures: Figures
    """Where figures go."""
    suspects: Sequence[str] = ()
    """Functions whose own checks failed (a failed line names those the script called)."""
    script: ScriptGlobals | None = None
    """Script globals supplied so far (for the fallback replica)."""
    built: Mapping[str, Built] | None = None
    """Linear systems kept in the child (for the linear fallback)."""
    drawn: set[tuple[str, str]] = field(default_factory=set)
    """(dataset, module) of the failing script runs already drawn: the other methods' runs
    show the same mistake, their figures would repeat it (the first run is always drawn)."""
    verified: dict[tuple[str, tuple[str, ...]], bool] = field(default_factory=dict)
    """(dataset, substituted functions) -> the loop with their references passed: run
    once per dataset, not per method."""


def check_script(
    worker: Worker, ref: Reference, module: str, ctx: ScriptContext
) -> list[CheckLine]:
    """The lines of ``module``.py (``linear`` or ``nonlinear``) run as a script with each
    method of ``ctx.methods`` it offers, on ``ref``'s dataset."""
    d = ref.dataset
    data = {k: np.asarray(v) for k, v in d.to_npz_dict().items()}
    methods = list(ctx.methods)
    if not methods:
        return []
    lines = _script_lines(worker, ref, module, ctx, data, methods)
    kept = (ctx.built or {}).get(d.name) if module == "linear" else None
    if kept is not None:  # the linear checks' system, kept for the fallback: no longer needed
        worker.drop(kept.stash)
    return lines


def _script_lines(
    worker: Worker,
    ref: Reference,
    module: str,
    ctx: ScriptContext,
    data: dict[str, np.ndarray],
    methods: list[str],
) -> list[CheckLine]:
    d = ref.dataset
    first = worker.script(module, data, d.n_poses, d.n_landmarks, methods[0])
    choices = first.extra.get("method_choices")
    offered = [m for m in methods if choices is None or m in choices]
    if choices is not None and methods[0] not in choices and offered:
        first = worker.script(module, data, d.n_poses, d.n_landmarks, offered[0])
    if _undrivable(first):
        return _fallback(worker, ref, module, ctx, _why_undrivable(first))
    lines: list[CheckLine] = []
    if not first.extra.get("has_method"):
        lines.append(_judge(worker, ref, module, None, first, ctx, 0))
        return [_remark(lines[0], f"{module}.py has no --method option: judged with its own")]
    together = _together(worker, ref, module, data, first, offered[1:])
    for k, method in enumerate(offered):
        if k == 0:
            out = first
        elif together:
            out = together[k - 1]
        else:
            out = worker.script(module, data, d.n_poses, d.n_landmarks, method)
        lines.append(_judge(worker, ref, module, method, out, ctx, k))
        if not out.ok and not out.timed_out and "solvers.solve" not in out.extra.get("calls", ()):
            rest = offered[k + 1 :]
            if rest:  # the method cannot matter: every other run would fail the same way
                lines[-1] = _remark(
                    lines[-1],
                    f"it fails before calling solve: --method {', '.join(rest)} not run",
                )
            break
    missing = [m for m in methods if m not in offered]
    if missing:
        lines.append(
            CheckLine(
                f"{module}.py (script)",
                f"--method {' / '.join(missing)}",
                "skip",
                d.name,
                f"{module}.py's --method does not offer {', '.join(map(repr, missing))} "
                f"(choices {choices})",
            )
        )
    extra = [c for c in choices or () if c not in METHODS]
    if extra and lines:
        lines[0] = _remark(
            lines[0],
            f"--method also offers {', '.join(map(repr, extra))}: not part of the course "
            "API, not checked",
        )
    return lines


def _together(
    worker: Worker,
    ref: Reference,
    module: str,
    data: dict[str, np.ndarray],
    first: CallOutcome,
    rest: list[str],
) -> list[CallOutcome]:
    """For a ``linear.py`` whose ``--method`` takes several: the ``rest`` of the methods in
    one run (the system is built once, as the script does), one outcome per method, its
    state the method's plot; empty when that is not possible (the caller then runs each
    method alone)."""
    if module != "linear" or len(rest) < 2 or not first.ok or not first.extra.get("many_methods"):
        return []
    d = ref.dataset
    out = worker.script(module, data, d.n_poses, d.n_landmarks, rest)
    xs = out.value.get("x") if out.ok and isinstance(out.value, dict) else None
    if xs is None or xs.shape != (len(rest), d.n_cols):
        return []
    shapes = list(out.extra.get("solve_shapes", ()))
    label = " ".join(rest)
    return [
        replace(
            out,
            value={"x": x},
            seconds=out.seconds / len(rest),
            extra={**out.extra, "solve_shapes": shapes[k : k + 1], "together": label},
        )
        for k, x in enumerate(xs)
    ]


def _undrivable(out: CallOutcome) -> bool:
    """The script could not be run as one: it refused the command line, or left no state
    and raised nothing."""
    if out.extra.get("exit") == PARSER_EXIT:
        return True
    return out.ok and not isinstance(out.value, dict)


def _why_undrivable(out: CallOutcome) -> str:
    if out.extra.get("exit") == PARSER_EXIT:
        argv = " ".join(out.extra.get("argv") or ())
        return f"its argument parser refused `{argv}` (exit status 2)"
    return str(out.extra.get("captured") or "it produced no state")


def _fallback(
    worker: Worker, ref: Reference, module: str, ctx: ScriptContext, why: str
) -> list[CheckLine]:
    """The replica of the course's pipeline with the student's functions, said so."""
    note = (
        f"{module}.py could not be run as a script ({why}): the course's pipeline was run "
        "with its functions instead"
    )
    if module == "linear":
        lines = check_linear_end_to_end(
            worker, ref, ctx.methods, ctx.figures, ctx.suspects, ctx.script, ctx.built
        )
    else:
        lines = check_gauss_newton(
            worker, ref, ctx.methods, ctx.iterations, ctx.figures, ctx.suspects, ctx.script
        )
    return [_remark(line, note) for line in lines]


def _label(module: str, ref: Reference, method: str | None) -> str:
    option = f" --method {method}" if method is not None else ""
    return f"python {module}.py {ref.dataset.name}.npz{option}: final state vs GTSAM"


def _judge(
    worker: Worker,
    ref: Reference,
    module: str,
    method: str | None,
    out: CallOutcome,
    ctx: ScriptContext,
    k: int,
) -> CheckLine:
    """One script run's line."""
    d = ref.dataset
    function = f"{module}.py (script)"
    check = _label(module, ref, method)
    if out.extra.get("together"):  # one run with several methods: this one's state
        check = f"python {module}.py {d.name}.npz --method {out.extra['together']}: the "
        check += f"{method} state vs GTSAM"
    calls = list(out.extra.get("calls", ()))
    shapes = [tuple(s) for s in out.extra.get("solve_shapes", ())]
    column = any(s == (d.n_cols, 1) for s in shapes)
    notes = list(out.extra.get("notes", ())) + stand_in_remarks(out)
    if not out.ok:
        line = call_failure(function, check, out, d.name)
        if out.error and "NameError" in out.error:  # raised by the script itself
            line = replace(line, diagnosis=(SCRIPT_NAME_ERROR,))
        if column:  # the step's shape, not the function the broadcast x then broke
            cause = _column_cause(d.n_cols, out)
            line = replace(line, diagnosis=(cause, *line.diagnosis), caused_by=())
        return _suspects(line.with_diagnosis(*notes), ctx.suspects, calls)
    x = out.value.get("x") if isinstance(out.value, dict) else None
    if x is None or x.size != d.n_cols:
        line = CheckLine(function, check, "fail", d.name, str(out.extra.get("captured")))
        return _suspects(line, ctx.suspects, calls)
    state = np.asarray(x, dtype=float).reshape(-1)
    line = agreement_line(function, check, ref, state, method or "script", out.seconds, notes)
    if line.failed:
        causes = [_column_cause(d.n_cols, out)] if column else []
        hint, inherited = (
            _replica_hint(worker, ref, method, ctx) if module == "nonlinear" else ([], None)
        )
        captured = f"the state judged is the one from {out.extra.get('captured')}"
        line = replace(line, diagnosis=(*causes, *line.diagnosis, *hint, captured))
        if inherited:
            return replace(line, calls=tuple(calls), caused_by=inherited)
    elif column:
        line = line.with_diagnosis(_column_copes(d.n_cols, module))
    drawn = (d.name, module)
    if k == 0 or (line.failed and drawn not in ctx.drawn):  # one figure of a failing script
        key = f"{d.name}-{module}-script-{method}"
        figs = _figure(ctx.figures, ref, state, method or "script", key)
        line = replace(line, figures=figs)
        if line.failed:
            ctx.drawn.add(drawn)
    return _suspects(line, ctx.suspects, calls)


def _column_cause(n: int, out: CallOutcome) -> str:
    rz = (
        " (sparseqr.rz returns z as (N, 1) and spsolve_triangular keeps that shape)"
        if out.shim_calls
        else ""
    )
    return (
        f"solve returned x of shape ({n}, 1){rz}, and the script's own loop does not "
        f"flatten it: x = x + dx turns x of shape ({n},) into ({n}, {n})"
    )


def _column_copes(n: int, module: str) -> str:
    copes = "own loop copes with it" if module == "nonlinear" else "copes with it"
    return (
        f"remark: solve returns x of shape ({n}, 1) (allowed: the course's solvers.py "
        f"documents x as (N, 1)); {module}.py {copes}, the course's starter loop "
        "x = x + dx would broadcast it to (N, N)"
    )


def _replica_hint(
    worker: Worker, ref: Reference, method: str | None, ctx: ScriptContext
) -> tuple[list[str], tuple[str, ...] | None]:
    """Whether the course's loop with the student's functions reaches the optimum (the
    replica as a diagnosis, never as the verdict) and, when it does not, whether it does
    with the reference in place of each failing function it calls
    (`substitution.CALLEES`): ``(remarks, inherited)``, ``inherited`` the functions whose
    references fix it (None: the run fails on its own, or nothing was substituted)."""
    if method is None:
        return [], None
    (line,) = check_gauss_newton(
        worker, ref, [method], ctx.iterations, Figures(None), (), ctx.script
    )
    if not line.failed:
        return [
            f"with the course's loop ({ctx.iterations} iterations of x = x + dx) the same "
            "functions reach GTSAM's optimum: the difference is in the script's own loop"
        ], None
    hints = [f"the course's loop with the same functions fails too: {line.detail}"]
    callees = tuple(f for f in CALLEES["nonlinear.py (script)"] if f in ctx.suspects)
    if not callees:
        return hints, None
    key = (ref.dataset.name, callees)
    if key not in ctx.verified:  # one run per dataset: the references do not depend on it
        (again,) = check_gauss_newton(
            worker, ref, [method], ctx.iterations, Figures(None), (), ctx.script, callees
        )
        ctx.verified[key] = not again.failed
    names = ", ".join(callees)
    if ctx.verified[key]:
        return [
            *hints,
            f"with the reference {names} in place of the student's, the course's loop "
            "reaches GTSAM's optimum: inherited, not a mistake of the script's",
        ], callees
    return [*hints, f"it fails with the reference {names} in place too: its own mistake"], None


def _remark(line: CheckLine, text: str) -> CheckLine:
    return replace(line, diagnosis=(*line.diagnosis, text))
