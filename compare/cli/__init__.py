"""The ``slam-xcheck`` command: argument parsing and exit codes only.

Each subcommand lives in its own module here with two functions::

    add_arguments(parser: argparse.ArgumentParser) -> None
    run(args: argparse.Namespace) -> int          # the exit code

``run`` builds a config, calls a library function that returns a result object, prints it
and maps it to an exit code (`compare.errors`). The tool's own input errors
(`native.DatasetError`, `compare.errors.CompareError`, `slam_gtsam.ConfigError`) become one
line on stderr and exit code 2; an unexpected exception is a bug: its traceback, then one
line "internal error" and exit code 3. Ctrl-C prints one line and exits 130.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

from ..errors import EXIT_BAD_INPUT as EXIT_BAD_INPUT
from ..errors import EXIT_DISAGREE as EXIT_DISAGREE
from ..errors import EXIT_INTERNAL as EXIT_INTERNAL
from ..errors import EXIT_INTERRUPTED as EXIT_INTERRUPTED
from ..errors import EXIT_NUMERICS as EXIT_NUMERICS
from ..errors import EXIT_OK as EXIT_OK
from ..errors import CompareError, NumericalFailure
from ..errors import UsageError as UsageError

EXIT_CODES_HELP = (
    "exit codes: 0 success (agreement), 1 disagreement or a failed check, 2 bad input, "
    "3 internal error (a bug: please report it with the traceback), 4 valid input that "
    "double precision cannot solve reliably, 130 interrupted"
)

SUBCOMMANDS: dict[str, str] = {
    "simulate": "simulate a dataset in the course schema and save it as .npz",
    "solve": "solve a dataset with one or more methods: timing, cost, RMSE, figures, JSON",
    "bench": "time native and GTSAM side by side (the course's tables), or --scaling",
    "homework": "check a course-API implementation (linear.py, solvers.py, ...) against GTSAM",
    "compare": "native vs GTSAM on datasets: agreement table, diagnosis, faults, report",
    "verify": "judge another solver's estimate against GTSAM's optimum: optimal or not, and why",
    "certify": "is a planar graph's estimate the global optimum? certificate, escape, lower chi2",
}
"""Subcommand name -> one-line help; the module is ``compare.cli.<name>``."""


def _version() -> str:
    """The installed distribution's version: its ``*.dist-info/METADATA`` read directly
    where it is on ``sys.path`` (importing ``importlib.metadata`` costs ~40 ms of
    ``--version``'s start-up), else `importlib.metadata`."""
    version = _dist_info_version("slam_xcheck")
    if version is not None:
        return version
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as metadata_version

    try:
        return metadata_version("slam-xcheck")
    except PackageNotFoundError:  # running from a source tree that was never installed
        return "unknown (not installed)"


def _dist_info_version(normalized: str) -> str | None:
    """``Version:`` of the first ``<normalized>-*.dist-info`` on ``sys.path``, or None."""
    import os

    for entry in sys.path:
        try:
            names = os.listdir(entry or ".")
        except OSError:
            continue
        for name in names:
            if name.startswith(f"{normalized}-") and name.endswith(".dist-info"):
                try:
                    with open(os.path.join(entry or ".", name, "METADATA")) as handle:
                        for line in handle:
                            if line.startswith("Version:"):
                                return line.partition(":")[2].strip()
                except OSError:
                    continue
    return None


class _VersionAction(argparse.Action):
    """``--version``: looks the version up only when asked (``importlib.metadata`` costs
    ~20 ms of every other command's start-up otherwise)."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=0, help="show the version and exit")

    def __call__(self, parser: argparse.ArgumentParser, *_args: object, **_kwargs: object) -> None:
        print(f"slam-xcheck {_version()}")  # on stdout, as argparse's own version action
        parser.exit()


def _input_errors() -> tuple[type[BaseException], ...]:
    """The tool's own input errors (exit 2); slam_gtsam's only if it is already imported."""
    from native.schema.dataset import DatasetError

    errors: list[type[BaseException]] = [DatasetError, CompareError]
    gtsam_side = sys.modules.get("slam_gtsam")
    if gtsam_side is not None:
        errors.append(gtsam_side.ConfigError)
    return tuple(errors)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser with every registered subcommand.

    With ``command``, only that subcommand's module is imported and given its arguments
    (the others keep their one-line help); without one (``--version``, ``--help``, an unknown
    command), none is. A subcommand module imports only the names its parser offers
    (`compare.cli.choices`); what it runs is imported by its ``run``. So ``slam-xcheck
    --version`` and ``slam-xcheck solve --help`` load neither numpy, scipy nor GTSAM
    (tests/test_cli_startup.py).
    """
    parser = argparse.ArgumentParser(
        prog="slam-xcheck",
        description="Solve 2D SLAM least squares natively and with GTSAM, and prove they agree.",
        epilog=EXIT_CODES_HELP,
    )
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text, epilog=EXIT_CODES_HELP)
        if name != command:
            continue
        module = importlib.import_module(f"compare.cli.{name}")
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``slam-xcheck``; returns the exit code (`compare.errors`).

    With no arguments it runs the main job, ``slam-xcheck compare data/*.npz --report
    out/report`` (`compare.cli.compare.main_job_argv`). Ctrl-C at any moment, while the
    subcommand's modules are still being imported included, is one line and exit 130.
    """
    try:
        return _main(list(sys.argv[1:] if argv is None else argv))
    except KeyboardInterrupt:
        print("slam-xcheck: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


@contextmanager
def summarized_warnings() -> Iterator[None]:
    """Numerical ``RuntimeWarning``s (numpy's "overflow encountered in multiply", with a
    source path) inside the block become one line on stderr at its end, however it ends;
    other warnings are shown as usual. Filters that turn warnings into errors still do."""
    with warnings.catch_warnings(record=True) as caught:
        try:
            yield
        finally:
            numeric = [w for w in caught if issubclass(w.category, RuntimeWarning)]
            for w in caught:
                if not issubclass(w.category, RuntimeWarning):
                    warnings.showwarning(w.message, w.category, w.filename, w.lineno)
            if numeric:
                kinds = ", ".join(dict.fromkeys(str(w.message) for w in numeric))
                print(
                    f"slam-xcheck: warning: {len(numeric)} floating-point warning(s) during "
                    f"the run ({kinds}): figures may hold inf or NaN",
                    file=sys.stderr,
                )


def _main(argv: list[str]) -> int:
    if not argv:
        from .compare import main_job_argv

        argv = main_job_argv()
        print(f"slam-xcheck: no arguments, running: slam-xcheck {' '.join(argv)}", file=sys.stderr)
    parser = build_parser(argv[0] if argv and argv[0] in SUBCOMMANDS else None)
    args = parser.parse_args(argv)
    run = getattr(args, "_run", None)
    if run is None:
        parser.print_help()
        return EXIT_OK
    try:
        with summarized_warnings():
            return int(run(args))
    except KeyboardInterrupt:
        raise
    except Exception as exc:
        if isinstance(exc, NumericalFailure):
            print(f"slam-xcheck: cannot solve reliably: {exc}", file=sys.stderr)
            return EXIT_NUMERICS
        if isinstance(exc, _input_errors()):
            print(f"slam-xcheck: error: {' '.join(str(exc).split())}", file=sys.stderr)
            return EXIT_BAD_INPUT
        traceback.print_exc()
        print(
            f"slam-xcheck: internal error: {type(exc).__name__}: {' '.join(str(exc).split())}"
            " (a bug of slam-xcheck; the traceback is above)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL


if __name__ == "__main__":
    raise SystemExit(main())
