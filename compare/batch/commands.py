"""The batch commands behind ``slam-xcheck homework --batch`` and ``compare --batch``.

The CLI modules parse; these functions take the parsed options, run the batch and print
the summary; they return the exit code (0 every row passes, 1 some row does not) and
raise `BatchError` for bad input (exit code 2).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from native.schema.dataset import Dataset

from .engine import CONNECT_TIMEOUT, EngineConfig
from .errors import BatchError
from .security import tls_files

if TYPE_CHECKING:
    from .sweep import CompareOptions

DEFAULT_HOMEWORK_OUT = Path("out") / "gradebook"
"""Output folder of ``homework --batch`` without ``--report`` (below the current folder)."""

DEFAULT_COMPARE_OUT = Path("out") / "sweep"
"""Output folder of ``compare --batch`` without ``--report``."""


def add_engine_arguments(parser: argparse.ArgumentParser) -> None:
    """``--jobs``, ``--scheduler`` and ``--force``, shared by both batch commands."""
    parser.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="N",
        help="with --batch: worker processes of the local Dask cluster (default: one per core)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="with --batch: run on an existing Dask cluster instead: tls://host:8786 with "
        "mutual TLS (docs/cluster-tls.md), or tcp:// on loopback",
    )
    parser.add_argument(
        "--tls-ca-file",
        type=Path,
        metavar="PEM",
        help="with --scheduler tls://: the cluster's CA certificate",
    )
    parser.add_argument(
        "--tls-cert",
        type=Path,
        metavar="PEM",
        help="with --scheduler tls://: this client's certificate",
    )
    parser.add_argument(
        "--tls-key",
        type=Path,
        metavar="PEM",
        help="with --scheduler tls://: its private key (if not in --tls-cert)",
    )
    parser.add_argument(
        "--insecure",
        action="store_true",
        help="with --scheduler: allow plain tcp:// off loopback (anyone reaching the port "
        "runs code as you)",
    )
    parser.add_argument(
        "--connect-timeout",
        type=float,
        default=CONNECT_TIMEOUT,
        metavar="S",
        help="with --scheduler: seconds to connect and find a worker "
        f"(default {CONNECT_TIMEOUT:g})",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="with --batch: re-run unchanged items too, and write into a folder holding "
        "another batch's gradebook",
    )


def engine_config(args: argparse.Namespace) -> EngineConfig:
    """The `EngineConfig` of ``--jobs`` / ``--scheduler`` and its TLS options."""
    if args.jobs is not None and args.scheduler is not None:
        raise BatchError("--jobs and --scheduler exclude each other (the cluster has its workers)")
    remote = {
        "scheduler": args.scheduler,
        "tls": tls_files(args.tls_ca_file, args.tls_cert, args.tls_key),
        "insecure": args.insecure,
        "connect_timeout": args.connect_timeout,
    }
    if args.jobs is None:
        return EngineConfig(**remote)
    return EngineConfig(jobs=args.jobs, **remote)


def _say(quiet: bool) -> Any:
    def say(message: str) -> None:
        if not quiet:
            print(f"slam-xcheck: {message}", file=sys.stderr, flush=True)

    return say


def homework_batch(args: argparse.Namespace, datasets: Sequence[Dataset], config: Any) -> int:
    """``slam-xcheck homework --batch DIR``: grade every sub-folder, write the gradebook."""
    if args.folder is not None:
        raise BatchError(f"give either DIR ({args.folder}) or --batch {args.batch}, not both")
    if args.gradescope is not None:
        raise BatchError(
            "--gradescope writes one submission's results.json; with --batch, --weights "
            "fills the gradebook's score columns"
        )
    if args.json is not None:
        raise BatchError("--json with --batch: the rows are written as gradebook.json")
    from .grading import grade_class, read_roster  # the grading loads on use only

    engine = engine_config(args)
    roster = read_roster(args.roster) if args.roster is not None else None
    score = None
    if args.weights is not None:
        from compare.homework.gradescope import WeightsError, card_score, load_weights

        try:
            weights = load_weights(args.weights)
        except WeightsError as exc:
            raise BatchError(str(exc)) from None

        def score(card: Any) -> tuple[float, float]:
            return card_score(card, weights)

    out = args.report if args.report is not None else DEFAULT_HOMEWORK_OUT
    data_files = [Path(d.path) for d in datasets if d.path is not None]
    result = grade_class(
        args.batch,
        data_files,
        datasets,
        config,
        out,
        engine=engine,
        roster=roster,
        force=args.force,
        quiet=args.quiet,
        score=score,
        say=_say(args.quiet),
    )
    width = max([len(r["id"]) for r in result.rows] + [2])
    for row in result.rows:
        what = row["error"] or (", ".join(row["failing_functions"]) or "")
        print(
            f"{row['id']:<{width}}  {row['verdict']:<10}  {row['passed']:>3} passed "
            f"{row['failed']:>3} failed  {what}".rstrip()
        )
    print(result.summary())
    print(f"wrote {', '.join(str(p) for p in result.files)}")
    return 0 if result.passed else 1


def add_compare_batch_arguments(parser: argparse.ArgumentParser) -> None:
    """``--batch SOURCE``, the engine options and ``--quiet`` of ``slam-xcheck compare``."""
    parser.add_argument(
        "--batch",
        metavar="SOURCE",
        help="compare many datasets: a folder (its *.npz), a quoted glob, or a sweep spec "
        "(.toml: [base], [grid] of simulate parameters, seeds); summary.csv/.json, "
        "report.md and reports/NAME/ go to --report DIR (default out/sweep)",
    )
    add_engine_arguments(parser)
    parser.add_argument("--quiet", action="store_true", help="with --batch: no progress bar")


def dataset_batch(args: argparse.Namespace, options: CompareOptions) -> int:
    """``slam-xcheck compare --batch SOURCE``: compare each dataset, write the summary."""
    if args.data:
        raise BatchError(
            f"give either DATA files ({args.data[0]}, ...) or --batch {args.batch}, not both"
        )
    if args.json is not None:
        raise BatchError("--json with --batch: the summary is written as summary.json")
    from .sweep import compare_batch  # the sweep (native.simulate, Dask) loads on use only

    out = args.report if args.report is not None else DEFAULT_COMPARE_OUT
    result = compare_batch(
        args.batch,
        options,
        out,
        engine=engine_config(args),
        force=args.force,
        quiet=args.quiet,
        say=_say(args.quiet),
    )
    width = max([len(r["dataset"]) for r in result.rows] + [7])
    for r in result.rows:
        figures = "  ".join(
            f"{label} {r[c]:.1e}" if r[c] is not None else f"{label} -"
            for label, c in (
                ("shape", "worst_shape"),
                ("offset", "worst_offset"),
                ("cost", "worst_cost_rel"),
            )
        )
        what = r["error"] or figures
        print(f"{r['dataset']:<{width}}  {r['verdict']:<8}  {what}")
    print(result.summary())
    print(f"wrote {', '.join(str(p) for p in result.files)}")
    return 0 if result.passed else 1
