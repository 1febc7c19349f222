"""`check_homework`: run every check of a student folder and collect the report card."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal, get_args

from native.schema.dataset import Dataset

from .card import CheckLine, PhaseTime, ReportCard
from .checks.init_states import check_init_states
from .checks.isolation import check_isolation, check_utils
from .checks.linear import Built, check_coverage, check_linear_module
from .checks.nonlinear import (
    check_bearing_range,
    check_jacobian,
    check_nonlinear_coverage,
    check_nonlinear_system,
    check_odometry,
    check_warp2pi,
    probe_states,
)
from .checks.script_globals import ScriptGlobals
from .checks.scripts import ScriptContext, check_script
from .checks.solvers import METHODS, check_solvers
from .checks.substitution import failing_callees
from .figures import Figures
from .reference import Reference
from .sandbox.bubblewrap import SandboxError, probe
from .sandbox.child.standins import SCRIPT_ONLY_MODULES
from .sandbox.child.worker import COURSE_MODULES
from .sandbox.runner import DEFAULT_MEMORY_LIMIT, DEFAULT_TIMEOUT, Worker, WorkerError

CheckGroup = Literal["linear", "solvers", "nonlinear", "end_to_end", "isolation"]
"""Groups of checks: ``linear`` (linear.create_linear_system), ``solvers``, ``nonlinear``
(function probes, init_states, create_linear_system at several points), ``end_to_end``
(the student's own scripts run, their final states vs GTSAM), ``isolation`` (dependence
on arguments only, utils)."""

CHECK_GROUPS: tuple[str, ...] = get_args(CheckGroup)

GAUSS_NEWTON_ITERATIONS = 10
"""Iterations of the course's loop (its ``nonlinear.py`` runs 10)."""

PINV_MAX_UNKNOWNS = 1000
"""Largest N on which the student's dense ``pinv`` runs by default: an SVD of the dense
N x N ``AᵀA`` costs O(N³) (2d_linear, N = 2200, takes tens of seconds here, and the
end-to-end solve repeats it per dataset); the small general systems always run it."""


class HomeworkError(Exception):
    """The folder cannot be checked at all (one line; the CLI's exit code 2)."""


@dataclass(frozen=True)
class HomeworkConfig:
    """How `check_homework` runs."""

    methods: tuple[str, ...] = METHODS
    """Solver methods to check and to drive the scripts with."""
    groups: tuple[str, ...] = CHECK_GROUPS
    """Check groups to run (`CheckGroup`)."""
    iterations: int = GAUSS_NEWTON_ITERATIONS
    """Gauss-Newton iterations of the course's loop (the replica, `checks.end_to_end`: run
    where a ``nonlinear.py`` cannot be run as a script, and as a diagnosis)."""
    timeout: float = DEFAULT_TIMEOUT
    """Seconds one call of the student's code may take."""
    memory_limit: int = DEFAULT_MEMORY_LIMIT
    """Memory of the submission [bytes]: ``RLIMIT_AS`` of each process, and the bound on
    their summed resident memory (`compare.homework.sandbox.runner.Worker`)."""
    unsandboxed: bool = False
    """Run the student's code without the sandbox, with the grader's privileges (the card
    says so). Without it, a machine that cannot create the sandbox is refused."""
    report_dir: Path | None = None
    """Where figures are written (None: no figures)."""
    seed: int = 16833
    """Seed of the probe states and perturbed points."""
    pinv_max_unknowns: int | None = PINV_MAX_UNKNOWNS
    """Run ``solve(A, b, 'pinv')`` only on datasets with at most this many unknowns N (a
    skipped line says so); None runs it everywhere."""
    progress: Callable[[str], None] | None = field(default=None, compare=False)
    """Called with a short message before each stage (the CLI prints them to stderr)."""

    def __post_init__(self) -> None:
        unknown = [g for g in self.groups if g not in CHECK_GROUPS]
        if unknown:
            raise ValueError(
                f"unknown check group(s) {', '.join(unknown)}; known: {', '.join(CHECK_GROUPS)}"
            )
        bad = [m for m in self.methods if m not in METHODS]
        if bad:
            raise ValueError(f"unknown method(s) {', '.join(bad)}; known: {', '.join(METHODS)}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be at least 1, got {self.iterations}")
        if self.timeout <= 0:
            raise ValueError(f"timeout must be positive, got {self.timeout}")


def check_homework(
    folder: str | Path, datasets: Sequence[Dataset], config: HomeworkConfig | None = None
) -> ReportCard:
    """Check a student's course files against GTSAM, function by function.

    Parameters
    ----------
    folder : str or Path
        Folder holding the student's ``linear.py``, ``solvers.py``, ``nonlinear.py``,
        ``utils.py`` (any subset; absent files' checks are skipped).
    datasets : sequence of Dataset
        Linear datasets drive ``linear.py`` and the solvers; bearing-range ones drive
        ``nonlinear.py``.
    config : HomeworkConfig, optional

    Returns
    -------
    ReportCard

    Raises
    ------
    HomeworkError
        The folder does not exist, holds none of the course files, or the worker process
        cannot start.
    """
    config = HomeworkConfig() if config is None else config
    start, start_cpu = time.perf_counter(), time.process_time()
    path = Path(folder)
    if not path.is_dir():
        raise HomeworkError(f"{folder}: not a folder")
    present = [m for m in COURSE_MODULES if (path / f"{m}.py").is_file()]
    if not present:
        raise HomeworkError(
            f"{folder}: none of {', '.join(m + '.py' for m in COURSE_MODULES)} is there"
        )
    sandbox, sandbox_note = _sandbox(folder, config.unsandboxed)
    try:
        worker = Worker(
            path,
            timeout=config.timeout,
            memory_limit=config.memory_limit,
            sandbox=not config.unsandboxed,
        )
        worker.start()
    except WorkerError as exc:
        raise HomeworkError(f"{folder}: {exc}") from None
    clock = _Clock(worker, start, cpu=start_cpu)
    clock.lap("start")
    try:
        run = _Run(worker, config, datasets)
        for ref in (*run.linear_refs, *run.nonlinear_refs):
            ref.warm()  # once per batch when the batch shared them (`Reference.adopt`)
        clock.lap("reference")
        for group in CHECK_GROUPS:
            if group in config.groups:
                _GROUPS[group](run)
                clock.lap(group)
        lines = run.lines + run.script.lines()
        notes = _notes(worker, present)
        notes.insert(0, sandbox_note)
        environment = {
            "python": worker.python_version,
            "numpy": worker.numpy_version,
            **worker.versions,
            "sandbox": sandbox,  # the short form; the note above holds the sentence
        }
    finally:
        worker.close()
    clock.lap("close")
    return ReportCard(
        folder=str(folder),
        datasets=tuple(d.name for d in datasets),
        lines=tuple(lines),
        notes=tuple(notes),
        seconds=time.perf_counter() - start,
        environment=environment,
        timing=tuple(clock.phases),
    )


@dataclass
class _Clock:
    """Laps of a check: each phase's wall time and the student's share of it
    (`Worker.student_seconds`)."""

    worker: Worker
    last: float
    theirs: float = 0.0
    cpu: float = field(default_factory=time.process_time)
    phases: list[PhaseTime] = field(default_factory=list)

    def lap(self, phase: str) -> None:
        now, theirs, cpu = time.perf_counter(), self.worker.student_seconds, time.process_time()
        self.phases.append(PhaseTime(phase, now - self.last, theirs - self.theirs, cpu - self.cpu))
        self.last, self.theirs, self.cpu = now, theirs, cpu


@dataclass
class _Run:
    """The state one `check_homework` run shares between its check groups."""

    worker: Worker
    """The child serving the student's folder."""
    config: HomeworkConfig
    """How the run goes."""
    datasets: Sequence[Dataset]
    """Every dataset given."""
    lines: list[CheckLine] = field(default_factory=list)
    """The card's lines so far, in run order."""
    script: ScriptGlobals = field(default_factory=ScriptGlobals)
    """Script globals supplied so far (and their one failure line each)."""
    built: dict[str, Built] = field(default_factory=dict)
    """Linear systems the linear checks kept in the child, by dataset name."""

    def __post_init__(self) -> None:
        self.linear_refs = [Reference.of(d) for d in self.datasets if d.model == "linear"]
        self.nonlinear_refs = [Reference.of(d) for d in self.datasets if d.model == "bearing_range"]
        self.figures = Figures(self.config.report_dir)
        self.has = set(self.worker.files)

    def say(self, message: str) -> None:
        """Report progress (when the config asks for it)."""
        if self.config.progress is not None:
            self.config.progress(message)

    def skip(self, function: str, why: str) -> None:
        """A skipped line for all of ``function``'s checks."""
        self.lines.append(CheckLine(function, "all checks", "skip", "", why))

    def methods(self, d: Dataset) -> tuple[str, ...]:
        """The methods to run on ``d`` (`_methods`)."""
        return _methods(self.config, d, self.lines)


def _linear_group(run: _Run) -> None:
    if "linear" not in run.has:
        run.skip("linear.py", "not in the folder")
    elif not run.linear_refs:
        run.skip("linear.py", "no linear dataset given")
    else:
        run.say("linear.create_linear_system")
        run.lines += check_linear_module(run.worker, run.linear_refs, run.script, run.built)
        run.lines += check_coverage(run.worker, "linear", run.script)


def _solvers_group(run: _Run) -> None:
    if "solvers" not in run.has:
        run.skip("solvers.py", "not in the folder")
        return
    run.say("solvers")
    smallest = sorted(run.linear_refs, key=lambda r: r.dataset.n_rows)[:1]
    run.lines += check_solvers(
        run.worker,
        smallest,
        run.config.methods,
        figures=run.figures,
        dataset_methods=run.methods(smallest[0].dataset) if smallest else None,
    )


def _nonlinear_group(run: _Run) -> None:
    if "nonlinear" not in run.has:
        run.skip("nonlinear.py", "not in the folder")
        return
    worker, lines = run.worker, run.lines
    run.say("nonlinear functions at probe states")
    probes = probe_states(run.config.seed)
    lines.append(check_warp2pi(worker))
    lines.append(check_odometry(worker, probes))
    br_lines, z = check_bearing_range(worker, probes)
    lines += br_lines
    lines += check_jacobian(worker, probes, z, not any(ln.failed for ln in br_lines))
    callees = failing_callees("nonlinear.create_linear_system", lines)
    lines += check_nonlinear_coverage(worker, run.script, callees)
    for ref in run.nonlinear_refs:
        run.say(f"nonlinear.init_states, create_linear_system on {ref.dataset.name}")
        lines.append(check_init_states(worker, ref.dataset, run.script))
        lines += check_nonlinear_system(worker, ref, run.config.seed, run.script, callees)
    lines[:] = [_helper_caused(line, lines) for line in lines]


def _end_to_end_group(run: _Run) -> None:
    failing = list(dict.fromkeys(ln.function for ln in run.lines if ln.failed))
    suspects = {
        "linear": [f for f in failing if f.startswith(("linear.", "solvers."))],
        "nonlinear": [f for f in failing if not f.startswith("linear.")],
    }
    # Without a trace (the script crashed early) these lists are the fallback; with
    # one, each line keeps only the functions it called.
    refs = {"linear": run.linear_refs, "nonlinear": run.nonlinear_refs}
    for module in ("linear", "nonlinear"):
        if not {module, "solvers"} <= run.has:
            if refs[module]:
                run.skip(f"{module}.py (script)", f"needs {module}.py and solvers.py")
            continue
        for ref in refs[module]:
            run.say(f"{module}.py as a script on {ref.dataset.name}")
            context = ScriptContext(
                run.methods(ref.dataset),
                run.config.iterations,
                run.figures,
                suspects[module],
                run.script,
                run.built,
            )
            run.lines += check_script(run.worker, ref, module, context)


def _isolation_group(run: _Run) -> None:
    run.say("dependence on arguments only")
    isolation = check_isolation(run.worker, [m for m in COURSE_MODULES if m in run.has])
    run.lines += [_explained_by(run.script, line) for line in isolation]
    if "utils" in run.has:
        run.lines.append(check_utils(run.worker))


_GROUPS: dict[str, Callable[[_Run], None]] = {
    "linear": _linear_group,
    "solvers": _solvers_group,
    "nonlinear": _nonlinear_group,
    "end_to_end": _end_to_end_group,
    "isolation": _isolation_group,
}
"""Each check group's runner, in `CHECK_GROUPS` order."""


def _sandbox(folder: str | Path, unsandboxed: bool) -> tuple[str, str]:
    """What the student's code runs in: ``(short form for the environment block, the
    card's note)``; `HomeworkError` when the sandbox cannot be created and ``unsandboxed``
    does not allow running without it."""
    try:
        version = probe()
    except SandboxError as exc:
        if not unsandboxed:
            raise HomeworkError(
                f"{folder}: cannot sandbox the student's code: {exc}; pass --unsandboxed to "
                "run it with your own privileges"
            ) from None
        what = f"none (--unsandboxed; the sandbox is unavailable: {exc})"
        return what, f"UNSANDBOXED: {what}"
    if unsandboxed:
        what = f"none (--unsandboxed; {version} was available)"
        return what, f"UNSANDBOXED: {what}"
    sentence = f"{version}: namespaces, read-only system, private scratch (README threat model)"
    return version, f"sandbox: {sentence}"


def _methods(config: HomeworkConfig, d: Dataset, lines: list[CheckLine]) -> tuple[str, ...]:
    """``config.methods`` without ``pinv`` where N exceeds ``config.pinv_max_unknowns``
    (a skipped line in ``lines`` says so)."""
    limit = config.pinv_max_unknowns
    if "pinv" not in config.methods or limit is None or d.n_cols <= limit:
        return config.methods
    lines.append(
        CheckLine(
            "solvers.solve_pinv",
            "solve(A, b, 'pinv') on the dataset",
            "skip",
            d.name,
            f"not run: N = {d.n_cols} > {limit} (a dense pinv of AᵀA; --pinv-everywhere runs it)",
        )
    )
    return tuple(m for m in config.methods if m != "pinv")


HELPER_SIGNS: dict[str, str] = {
    "(check warp2pi)": "nonlinear.warp2pi",
    "the predicted bearing is off by π": "nonlinear.bearing_range_estimation",
    "row of the measurement Jacobian has the wrong sign": "nonlinear.compute_meas_obs_jacobian",
}
"""Phrases of a ``create_linear_system`` diagnosis that point at a helper it calls: when
that helper's own probe failed too, the system's failure is its consequence."""


def _helper_caused(line: CheckLine, lines: Sequence[CheckLine]) -> CheckLine:
    """``line`` marked as caused by a failing helper its first diagnosis points at."""
    if not (line.failed and line.diagnosis) or line.caused_by:
        return line
    failing = {ln.function for ln in lines if ln.failed}
    owners = tuple(h for sign, h in HELPER_SIGNS.items() if sign in line.diagnosis[0])
    owners = tuple(h for h in owners if h in failing and h != line.function)
    return replace(line, caused_by=owners) if owners else line


def _explained_by(script: ScriptGlobals, line: CheckLine) -> CheckLine:
    """An isolation failure that names a global already reported (and supplied) by
    ``script`` is a consequence of that report, not a root cause of its own."""
    if not line.failed:
        return line
    module = line.function.removesuffix(".py")
    owners = [
        function
        for function, name in script.reported
        if function.startswith(f"{module}.") and any(f"'{name}'" in d for d in line.diagnosis)
    ]
    return replace(line, caused_by=tuple(dict.fromkeys(owners))) if owners else line


def _notes(worker: Worker, present: Sequence[str]) -> list[str]:
    notes = []
    absent = [m + ".py" for m in COURSE_MODULES if m not in present]
    if absent:
        notes.append(f"not in the folder: {', '.join(absent)} (their checks were skipped)")
    for name, importer in sorted(worker.supplied.items()):
        what = SCRIPT_ONLY_MODULES.get(name, "script-only module")
        notes.append(
            f"'{name}' ({what}) is not installed: imported by {importer}, it was stood in "
            "by a do-nothing module"
        )
    if worker.stand_ins_used:
        notes.append("checked functions used stand-ins: " + ", ".join(worker.stand_ins_used))
    if worker.shim_calls:
        notes.append(
            "sparseqr.rz was answered by the compatibility shim for the course's fork "
            f"(z as (N, 1)): {', '.join(worker.shim_calls)}"
        )
    if worker.restarts:
        notes.append(
            f"the worker process was restarted {worker.restarts} time(s) after a timeout or crash"
        )
    return notes
