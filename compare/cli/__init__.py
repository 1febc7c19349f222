"""The ``slam-xcheck`` command: argument parsing and exit codes only.

Each subcommand lives in its own module here with two functions::

    add_arguments(parser: argparse.ArgumentParser) -> None
    run(args: argparse.Namespace) -> int          # the exit code

``run`` builds a config, calls a library function that returns a result object, prints it
and maps it to an exit code. Known errors (`native.DatasetError`, `UsageError`) become one
line on stderr and exit code 2; nothing known ends in a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from native.dataset import DatasetError

SUBCOMMANDS: dict[str, str] = {
    "simulate": "simulate a dataset in the course schema and save it as .npz",
    "solve": "solve a dataset with one or more methods: timing, cost, RMSE, figures, JSON",
    "bench": "time native and GTSAM side by side (the course's tables), or --scaling",
    "homework": "check a course-API implementation (linear.py, solvers.py, ...) against GTSAM",
    "compare": "native vs GTSAM on datasets: agreement table, diagnosis, faults, report",
}
"""Subcommand name -> one-line help; the module is ``compare.cli.<name>``."""

EXIT_OK, EXIT_DISAGREE, EXIT_BAD_INPUT = 0, 1, 2


class UsageError(Exception):
    """A request that cannot be carried out as asked (one line, exit code 2)."""

    @classmethod
    def about(cls, name: str, exc: BaseException) -> UsageError:
        """``name: message`` on one line, not repeating ``name`` when the message (from
        `slam_gtsam` or `native`) already starts with it."""
        text = " ".join(str(exc).split())
        return cls(text if text.startswith(f"{name}: ") else f"{name}: {text}")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser with every registered subcommand.

    With ``command``, only that subcommand's module is imported and given its arguments
    (the others keep their one-line help): ``slam-xcheck compare`` then does not pay for
    importing matplotlib and the homework checker (~0.6 s).
    """
    parser = argparse.ArgumentParser(
        prog="slam-xcheck",
        description="Solve 2D SLAM least squares natively and with GTSAM, and prove they agree.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if command is not None and name != command:
            continue
        module = importlib.import_module(f"compare.cli.{name}")
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``slam-xcheck``; returns the exit code.

    With no arguments it runs the main job, ``slam-xcheck compare data/*.npz --report
    out/report`` (`compare.cli.compare.main_job_argv`).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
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
        return int(run(args))
    except (DatasetError, UsageError) as exc:
        print(f"slam-xcheck: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("slam-xcheck: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
