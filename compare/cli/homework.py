"""``slam-xcheck homework``: check a course-API implementation against GTSAM.

::

    slam-xcheck homework DIR [--data FILE ...] [--model linear|bearing_range]
                             [--report DIR] [--json FILE] [--method M ...]
                             [--checks GROUP ...] [--iterations N] [--timeout S]
                             [--memory-limit GIB] [--unsandboxed] [--pinv-everywhere]
                             [--verbose | --failures-only] [--quiet]
                             [--gradescope FILE] [--weights FILE]
    slam-xcheck homework --batch SUBMISSIONS [--roster CSV] [--jobs N | --scheduler ADDRESS]
                             [--force] [--report DIR] [--weights FILE] [options above]

``DIR`` holds the student's ``linear.py``, ``solvers.py``, ``nonlinear.py`` and ``utils.py``
(unmodified; any subset). Their code runs in a child process (`compare.homework.sandbox.runner`)
inside a bubblewrap sandbox (`compare.homework.sandbox.bubblewrap`; no network, read-only system,
one private scratch folder, an empty environment, its own PID namespace, none of this project's
packages importable; the README's "Grading untrusted submissions"): timeouts, a memory limit,
matplotlib's Agg backend, no windows, the ``sparseqr.rz`` ``permc_spec`` shim, stand-ins for
script-only modules such as ``tyro`` and ``ipdb``. Where the sandbox cannot be created the
run is refused (exit 2) unless ``--unsandboxed`` is given; the card and the JSON's
``environment.sandbox`` say what the code ran in.

The end-to-end checks run the student's own ``linear.py`` and ``nonlinear.py`` as scripts
(``python nonlinear.py DATA --method M`` for every course method their ``--method`` offers;
the data path given the way their parser asks for it, ``input()`` answered, the state they
hand to ``plot_traj_and_landmarks`` judged against GTSAM); the rules, each with the course
text it comes from, are in ``docs/homework-rules.md``.

Without ``--data`` the checks run on the project's own datasets (``data/*.npz``: anisotropic,
correlated covariances, which the course files' isotropic ones would hide); the model of
each file is decided as in ``slam-xcheck solve`` (``--model``, the file's ``model`` key, its
name).

Prints the report card: a summary block first (the verdict; one line per root cause — a
student function, what is wrong with it, how many failed checks it explains), then the
failures most important first (wrong values, broken contracts, crashes, dependence on
globals; root causes before the end-to-end checks they explain) with their diagnoses, then
the passing checks collapsed to one line per function. ``--verbose`` prints every check in
run order, ``--failures-only`` the summary and the failures.
``--report DIR`` writes ``DIR/report.md`` with the figures (the student's estimate against
GTSAM's, the spy of each factor); ``--json FILE`` the card as JSON::

    {"folder", "passed", "counts": {"pass", "fail", "skip"}, "datasets": [name, ...],
     "lines": [{"function", "check", "verdict", "dataset", "detail", "diagnosis": [str],
                "figures": [path], "seconds", "category", "caused_by": [function],
                "calls": [function], "inherits": [function]}],
     "root_causes": [{"function", "what", "explains", "lines": [index], "category",
                      "consequences": [function], "inherits": [function]}],
     "notes": [str], "seconds",
     "timing": {"theirs", "ours", "phases": [{"phase", "seconds", "theirs", "ours"}]},
     "environment": {"python", "numpy", "scipy", "sparseqr", "sandbox"}}

Every line is kept, passing ones included. ``category`` is ``value`` | ``contract`` |
``crash`` | ``isolation``; ``calls`` are the student functions an end-to-end check ran (traced
in the student's process), ``caused_by`` the failing functions its failure is inherited from
(verified by running it with their references in place where the course's call graph allows,
`compare.homework.checks.substitution`), ``inherits`` those whose mistakes a line failing on
its own inherits too. A root cause's ``consequences`` are the other functions whose failed
lines it explains. ``timing`` splits the wall seconds of each phase (``start``,
``reference``, each check group, ``close``) into the student's code (``theirs``: inside calls
into it) and the checker's (``ours``).

``--gradescope FILE`` writes Gradescope's autograder ``results.json`` (one test per line;
points from ``--weights``, `compare.homework.gradescope`), also when the folder cannot be
checked (score 0 and the reason).

``--batch SUBMISSIONS`` checks every sub-folder the same way on Dask workers and writes
``gradebook.csv``, ``gradebook.json``, ``report.md`` (with the class overview: per root
cause, how many students and who), ``root_causes.csv`` and ``cards/ID/`` into ``--report DIR``
(default ``out/gradebook``), reusing unchanged results (`compare.batch`; README, "Grading a
class").

Exit code 0 when every check passes (with ``--batch``: every row), 1 when any fails, 2
when the folder, a data file or the batch's input cannot be used, or the sandbox cannot be
created and ``--unsandboxed`` was not given.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from compare.cli import EXIT_DISAGREE, EXIT_OK, UsageError, choices

if TYPE_CHECKING:
    from compare.homework.check import HomeworkConfig

PROJECT_DATA = Path(__file__).resolve().parents[2] / "data"
"""The project's own datasets (``data/*.npz``), the default ``--data``."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``slam-xcheck homework`` (names from `compare.cli.choices`: no heavy import)."""
    parser.add_argument(
        "folder", metavar="DIR", nargs="?", help="folder with the student's course files"
    )
    parser.add_argument(
        "--data",
        nargs="+",
        metavar="FILE",
        type=Path,
        help="dataset files (default: the project's data/*.npz)",
    )
    parser.add_argument(
        "--model", choices=choices.MODELS, help="measurement model of every --data file"
    )
    parser.add_argument(
        "--report", metavar="DIR", type=Path, help="write report.md and figures into DIR"
    )
    parser.add_argument("--json", metavar="FILE", type=Path, help="write the card as JSON")
    parser.add_argument(
        "--method",
        nargs="+",
        choices=choices.HOMEWORK_METHODS,
        default=list(choices.HOMEWORK_METHODS),
        help="solver methods to check and drive the scripts with (default: all)",
    )
    parser.add_argument(
        "--checks",
        nargs="+",
        choices=choices.HOMEWORK_CHECK_GROUPS,
        default=list(choices.HOMEWORK_CHECK_GROUPS),
        help="check groups to run (default: all)",
    )
    _add_run_arguments(parser)


def _add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """How the student's code runs: iterations, limits, sandbox, pinv, output verbosity."""
    parser.add_argument(
        "--iterations",
        type=int,
        default=choices.HOMEWORK_GAUSS_NEWTON_ITERATIONS,
        help="Gauss-Newton iterations of the course's loop, run where a nonlinear.py cannot "
        "be run as a script and as a diagnosis (default: %(default)s)",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=choices.HOMEWORK_TIMEOUT,
        help="seconds one call of the student's code may take (default: %(default)s)",
    )
    parser.add_argument(
        "--memory-limit",
        type=float,
        default=choices.HOMEWORK_MEMORY_LIMIT / 2**30,
        metavar="GIB",
        help="memory of the submission: address space of each of its processes and their "
        "summed resident memory (default: %(default)s GiB)",
    )
    parser.add_argument(
        "--unsandboxed",
        action="store_true",
        help="run the student's code without the bubblewrap sandbox, with your privileges "
        "(the default refuses a machine that cannot create the sandbox)",
    )
    parser.add_argument(
        "--pinv-everywhere",
        action="store_true",
        help=f"run the student's dense pinv on every dataset (default: only where N <= "
        f"{choices.HOMEWORK_PINV_MAX_UNKNOWNS})",
    )
    shown = parser.add_mutually_exclusive_group()
    shown.add_argument(
        "--verbose",
        action="store_true",
        help="print every check in run order (default: failures, then passes collapsed to "
        "one line per function)",
    )
    shown.add_argument(
        "--failures-only", action="store_true", help="print the summary and the failures only"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress messages on stderr")
    _add_grading_arguments(parser)


def _add_grading_arguments(parser: argparse.ArgumentParser) -> None:
    """Gradescope and batch grading options (`compare.homework.gradescope`, `compare.batch`)."""
    from compare.batch import add_engine_arguments

    parser.add_argument(
        "--gradescope", metavar="FILE", type=Path, help="write Gradescope's results.json to FILE"
    )
    parser.add_argument(
        "--weights",
        metavar="FILE",
        type=Path,
        help="points per check group (TOML or JSON: linear = 30, ...) for --gradescope and "
        "the gradebook's score (default: 1 point per check)",
    )
    parser.add_argument(
        "--batch",
        metavar="SUBMISSIONS",
        type=Path,
        help="grade every sub-folder of SUBMISSIONS (its name is the student id); "
        "gradebook.csv/.json, report.md and cards/ID/ go to --report DIR "
        "(default out/gradebook)",
    )
    parser.add_argument(
        "--roster", metavar="CSV", type=Path, help="with --batch: CSV with columns id,name"
    )
    add_engine_arguments(parser)


def _datasets(args: argparse.Namespace) -> list:
    from native.schema.dataset import load

    files = args.data
    if files is None:
        files = sorted(PROJECT_DATA.glob("*.npz"))
        if not files:
            raise UsageError(f"no datasets in {PROJECT_DATA}; pass --data FILE ...")
    return [load(f, args.model) for f in files]


def run(args: argparse.Namespace) -> int:
    """Run the checks, print the card, write the report and JSON; the exit code."""
    from compare.batch import homework_batch
    from compare.cli.output import report_folder
    from compare.homework.check import PINV_MAX_UNKNOWNS, HomeworkConfig

    datasets = _datasets(args)
    start = time.perf_counter()

    def progress(message: str) -> None:
        print(f"[{time.perf_counter() - start:6.1f} s] {message}", file=sys.stderr)

    try:
        config = HomeworkConfig(
            methods=tuple(args.method),
            groups=tuple(args.checks),
            iterations=args.iterations,
            timeout=args.timeout,
            memory_limit=int(args.memory_limit * 2**30),
            unsandboxed=args.unsandboxed,
            report_dir=args.report,
            pinv_max_unknowns=None if args.pinv_everywhere else PINV_MAX_UNKNOWNS,
            progress=None if args.quiet else progress,
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.batch is not None:
        return homework_batch(args, datasets, config)  # a BatchError is a CompareError: exit 2
    if args.folder is None:
        raise UsageError("no DIR given: pass a student's folder, or --batch SUBMISSIONS")
    weights = _weights(args)
    if args.report is None:
        return _check(args, datasets, config, weights)
    # refused before any work when a file is in the way or another run writes there; the
    # figures go to a temporary folder that replaces --report whole at the end
    with report_folder(args.report) as folder:
        return _check(args, datasets, dataclasses.replace(config, report_dir=folder), weights)


def _check(
    args: argparse.Namespace, datasets: list[Any], config: HomeworkConfig, weights: Any
) -> int:
    """One folder: check, print the card, write the report, Gradescope and JSON files."""
    from compare.cli.output import write_json, write_text_atomic
    from compare.homework.check import HomeworkError, check_homework
    from compare.homework.gradescope import error_results, results_json

    try:
        card = check_homework(args.folder, datasets, config)
    except HomeworkError as exc:
        if args.gradescope is not None:
            _write_gradescope(args.gradescope, error_results(str(exc)))
        raise UsageError(str(exc)) from None
    if args.gradescope is not None:
        _write_gradescope(args.gradescope, results_json(card.to_json_dict(), weights))
    print(card.pretty_str(verbose=args.verbose, failures_only=args.failures_only))
    if config.report_dir is not None:
        write_text_atomic(config.report_dir / "report.md", card.to_markdown())
    if args.json is not None:
        write_json(args.json, "homework", card.to_json_dict())
    return EXIT_OK if card.passed else EXIT_DISAGREE


def _weights(args: argparse.Namespace) -> dict[str, float] | None:
    from compare.homework.gradescope import load_weights

    if args.weights is None:
        return None
    return load_weights(args.weights)  # a WeightsError is a CompareError: exit 2


def _write_gradescope(path: Path, document: dict[str, Any]) -> None:
    """Gradescope's own format (no schema tag of ours), strict JSON, written atomically."""
    from compare.cli.output import finite, write_text_atomic

    write_text_atomic(path, json.dumps(finite(document), indent=2, allow_nan=False) + "\n")
