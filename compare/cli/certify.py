"""``slam-xcheck certify``: is an estimate of a planar graph its global optimum?

::

    slam-xcheck certify GRAPH [ESTIMATE] [--format g2o|toro|isam|gtsam] [--ignore-tags T ...]
                        [--estimate-format g2o|tum|poses|npz] [--match id|order]
                        [--convention gtsam|g2o] [--initial file|chordal] [--max-rank R]
                        [--output FILE [--output-format g2o|tum|poses|npz]]
                        [--json FILE] [--report DIR] [--verbose]

Without ESTIMATE the estimate is native's own optimum (Levenberg-Marquardt from the file's
vertices, or ``--initial chordal``). The certificate, the escape from a local minimum and
the refinement in chi2 are `compare.certify`; docs/certificate.md says what "certified"
promises. ``--output FILE`` writes the lowest chi2 found (the estimate itself when nothing
lower was found) in the format of ``--output-format`` or the suffix; ``--verbose`` also
times one native Gauss-Newton solve of the graph in the same run and prints the ratios.
A course ``.npz`` with the linear model is convex: "globally optimal: linear least squares"
(with an ESTIMATE, ``verify``'s rule says whether it is that optimum). Bearing-range factors
(the course's nonlinear model, toro/gtsam ``BR`` lines) are not covered: one line, exit 2.

``--json FILE``::

    {"schema": "slam-xcheck.certify/1", "verdict", "lambda_min", "eta", "chi2_estimate",
     "chi2_certified", "lower_found", "certificate": {...}, "escape": {...} | null,
     "seconds": {"descent", "certificate", "escape", "refinement", "total",
                 "gauss_newton" (--verbose)}, ...}
"""

from __future__ import annotations

import argparse
from pathlib import Path

from . import EXIT_DISAGREE, EXIT_OK, UsageError, choices

EXIT_HELP = (
    "exit codes: 0 certified (globally optimal), 1 not certified or not optimal (the last "
    "line says whether a lower chi2 was found and written), 2 bad input or not applicable, "
    "3 internal error, 130 interrupted"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``slam-xcheck certify``."""
    parser.epilog = EXIT_HELP
    parser.add_argument(
        "graph", type=Path, help="the problem: a planar graph file (or course .npz)"
    )
    parser.add_argument(
        "estimate", type=Path, nargs="?", help="the estimate (default: native's own optimum)"
    )
    parser.add_argument("--format", choices=choices.FORMATS, help="graph format (as for solve)")
    parser.add_argument("--ignore-tags", nargs="+", default=(), metavar="T", help="tags to skip")
    parser.add_argument(
        "--estimate-format", choices=choices.ESTIMATE_FORMATS, help="estimate format"
    )
    parser.add_argument(
        "--match", choices=("id", "order"), default="id", help="pair estimate poses by id or order"
    )
    parser.add_argument(
        "--convention",
        choices=choices.CONVENTIONS,
        default="gtsam",
        help="relative-pose residual of the chi2 the estimate is judged in",
    )
    parser.add_argument(
        "--initial",
        choices=choices.INITIALS,
        default="file",
        help="start of native's own optimum when no ESTIMATE is given",
    )
    parser.add_argument(
        "--max-rank", type=int, default=6, metavar="R", help="highest rank of the escape (>= 2)"
    )
    parser.add_argument("--output", type=Path, metavar="FILE", help="write the lowest chi2 found")
    parser.add_argument(
        "--output-format", choices=choices.ESTIMATE_FORMATS, help="format of --output"
    )
    parser.add_argument("--json", type=Path, metavar="FILE", help="write the report as JSON")
    parser.add_argument("--report", type=Path, metavar="DIR", help="write a report folder")
    parser.add_argument(
        "--verbose", action="store_true", help="time one native Gauss-Newton solve beside it"
    )


def run(args: argparse.Namespace) -> int:
    """Read, certify, print, write; the exit code."""
    from ..certify.files import certify_files
    from ..verify.output import check_output_path

    if args.max_rank < 2:
        raise UsageError(f"--max-rank {args.max_rank}: the escape needs rank 2 or more")
    check_output_path(args.json, "--json")
    check_output_path(args.output, "--output")
    if args.report is not None and args.report.exists() and not args.report.is_dir():
        raise UsageError(f"--report {args.report}: it is a file, not a folder")
    outcome = certify_files(args)
    print(outcome.text)
    for line in outcome.written:
        print(line)
    return EXIT_OK if outcome.exit_code == 0 else EXIT_DISAGREE
