"""``slam-xcheck bench``: the course's timing tables (native and GTSAM), and the scaling study.

::

    slam-xcheck bench DATA... [--repeats K] [--json FILE] [--markdown FILE]
                              [--methods M...] [--gtsam LABEL...] [--model MODEL]
                              [--baseline FILE]
    slam-xcheck bench --scaling [--max-measurements N] [--plot FILE] [--json FILE]
    slam-xcheck bench FILE.g2o... [--repeats K]      (pose graphs: native, GTSAM, g2o)

Tables go to stdout, progress to stderr (``--quiet`` silences it). The JSON fields are
documented in `compare.bench.report` (tables) and `compare.bench.scaling` (ladder);
``--baseline`` prints every row's median against an earlier ``--json`` document
(`compare.bench.baseline`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from compare.cli import EXIT_OK, UsageError
from compare.cli.output import SCHEMAS, write_json, write_text_atomic
from compare.cli.pose_graph_solve import POSE_GRAPH_SUFFIXES

DEFAULT_PLOT = "scaling.png"
"""Where ``--scaling`` writes its plot unless ``--plot`` says otherwise."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``slam-xcheck bench``."""
    parser.add_argument(
        "data",
        nargs="*",
        type=Path,
        metavar="DATA",
        help="dataset .npz files, or .g2o pose graphs (native, GTSAM and g2o side by side)",
    )
    parser.add_argument(
        "--repeats", type=int, default=5, metavar="K", help="timed runs of everything (default 5)"
    )
    parser.add_argument(
        "--warmup", type=int, default=1, metavar="W", help="untimed runs first (default 1)"
    )
    parser.add_argument(
        "--methods", nargs="+", metavar="M", help="native methods (default: every available one)"
    )
    parser.add_argument(
        "--gtsam",
        nargs="+",
        metavar="LABEL",
        help="GTSAM configurations, by label or substring (e.g. metis, gn/colamd); default: "
        "the direct solves for linear data, every optimizer for bearing-range",
    )
    parser.add_argument(
        "--model", choices=("linear", "bearing_range"), help="measurement model of the files"
    )
    parser.add_argument(
        "--blas-threads",
        default="1",
        metavar="N",
        help="BLAS/OpenMP threads while timing, or 'none' to leave the libraries' defaults "
        "(default 1: on small VMs more threads make dense LAPACK slower)",
    )
    parser.add_argument("--json", type=Path, metavar="FILE", help="write the JSON document")
    parser.add_argument("--markdown", type=Path, metavar="FILE", help="write a Markdown report")
    parser.add_argument(
        "--baseline",
        type=Path,
        metavar="FILE",
        help="an earlier bench --json document: also print each row's median against it",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    scaling = parser.add_argument_group("scaling study")
    scaling.add_argument(
        "--scaling", action="store_true", help="run the ladder of simulated problems instead"
    )
    scaling.add_argument(
        "--max-measurements",
        type=_count,
        metavar="N",
        help="largest rung (default 1e6; e.g. 1e5 for a quick look)",
    )
    scaling.add_argument(
        "--scaling-models",
        nargs="+",
        choices=("linear", "bearing_range"),
        metavar="MODEL",
        help="models of the ladder (default both)",
    )
    scaling.add_argument(
        "--plot", type=Path, metavar="FILE", help=f"PNG of the ladder (default {DEFAULT_PLOT})"
    )
    scaling.add_argument(
        "--sample-seconds",
        type=float,
        metavar="S",
        help="each child repeats its pipeline for at least S seconds, at most 5 runs, and "
        "keeps the medians (default 1; 0 = one run)",
    )
    scaling.add_argument(
        "--time-budget",
        type=float,
        metavar="S",
        help="skip a method whose extrapolated time exceeds S seconds (default 300)",
    )


def run(args: argparse.Namespace) -> int:
    """Run the tables or the ladder; print, write the files; exit code."""
    from compare.bench.runner import stderr_progress

    threads = _threads(args.blas_threads)
    progress = None if args.quiet else stderr_progress()
    if args.scaling:
        if args.data:
            raise UsageError("--scaling simulates its own problems; give no DATA with it")
        return _run_scaling(args, threads, progress)
    if not args.data:
        raise UsageError("give one or more DATA files, or --scaling")
    if any(Path(p).suffix.lower() in POSE_GRAPH_SUFFIXES for p in args.data):
        return _run_pose_graphs(args)
    from compare.bench.runner import BenchConfig, run_bench
    from native.solvers.registry import METHODS

    if args.repeats < 1:
        raise UsageError(f"--repeats must be at least 1, got {args.repeats}")
    if args.warmup < 0:
        raise UsageError(f"--warmup must be at least 0, got {args.warmup}")
    unknown = [m for m in args.methods or () if m not in METHODS]
    if unknown:
        raise UsageError(
            f"unknown method(s) {', '.join(unknown)}; choose from {', '.join(METHODS)}"
        )
    for path in args.data:
        if not path.is_file():
            raise UsageError(f"{path}: no such file")
    baseline = None
    if args.baseline is not None:  # read first: a bad baseline fails before the timing
        from compare.bench.baseline import BaselineError, load_baseline

        try:
            baseline = load_baseline(args.baseline)
        except BaselineError as exc:
            raise UsageError(str(exc)) from None
    config = BenchConfig(
        repeats=args.repeats,
        warmup=args.warmup,
        methods=tuple(args.methods) if args.methods else None,
        gtsam_configs=tuple(args.gtsam) if args.gtsam else None,
        model=args.model,
        blas_threads=threads,
    )
    report = run_bench(args.data, config, progress=progress)
    sys.stdout.write(report.text())
    document = report.to_json_dict()
    if baseline is not None:
        from compare.bench.baseline import baseline_ratios, baseline_text

        sys.stdout.write("\n" + baseline_text(baseline_ratios(document, baseline), args.baseline))
    _write_json(args.json, document)
    _write(args.markdown, report.markdown())
    return EXIT_OK


def _run_pose_graphs(args: argparse.Namespace) -> int:
    """Pose-graph files: native, GTSAM and g2o side by side (`compare.bench.pose_graph`)."""
    from compare.bench.pose_graph import run_files

    if not all(Path(p).suffix.lower() in POSE_GRAPH_SUFFIXES for p in args.data):
        raise UsageError("pass pose-graph files and .npz datasets in separate runs")
    for path in args.data:
        if not path.is_file():
            raise UsageError(f"{path}: no such file")
        if path.suffix.lower() != ".g2o":
            raise UsageError(f"{path}: bench reads pose graphs in g2o format (.g2o) only")
    if args.repeats < 1:
        raise UsageError(f"--repeats must be at least 1, got {args.repeats}")
    given = [
        o
        for o, v in (
            ("--json", args.json),
            ("--markdown", args.markdown),
            ("--baseline", args.baseline),
            ("--methods", args.methods),
            ("--gtsam", args.gtsam),
            ("--model", args.model),
        )
        if v
    ]
    if given:
        raise UsageError(f"{', '.join(given)}: for .npz datasets; pose graphs print one table")
    return run_files([str(p) for p in args.data], args.repeats, 30, read_speed=False)


def _run_scaling(args: argparse.Namespace, threads: int | None, progress: Any) -> int:
    from compare.bench.scaling import ScalingConfig, run_scaling

    fields: dict[str, Any] = {"blas_threads": threads}
    if args.max_measurements is not None:
        fields["max_measurements"] = args.max_measurements
    if args.scaling_models:
        fields["models"] = tuple(args.scaling_models)
    if args.methods:
        fields["native_methods"] = tuple(args.methods)
    if args.gtsam:
        fields["gtsam_orderings"] = tuple(args.gtsam)
    if args.sample_seconds is not None:
        fields["min_sample_seconds"] = args.sample_seconds
    if args.time_budget is not None:
        fields["time_budget_seconds"] = args.time_budget
    config = ScalingConfig(**fields)
    if not config.ladder():
        raise UsageError(f"no rung at or below {args.max_measurements:,} measurements")
    report = run_scaling(config, progress=progress)
    sys.stdout.write(report.text())
    plot = report.plot(args.plot or Path(DEFAULT_PLOT))
    print(f"plot: {plot}")
    _write_json(args.json, report.to_json_dict())
    return EXIT_OK


def _count(text: str) -> int:
    """``100000``, ``1e5`` or ``100_000`` as a positive int."""
    try:
        value = float(text.replace("_", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if value < 1 or value != int(value):
        raise argparse.ArgumentTypeError(f"must be a positive whole number, got {text!r}")
    return int(value)


def _threads(text: str) -> int | None:
    if text.lower() == "none":
        return None
    try:
        value = int(text)
    except ValueError:
        raise UsageError(f"--blas-threads must be a number or 'none', got {text!r}") from None
    if value < 1:
        raise UsageError(f"--blas-threads must be at least 1, got {value}")
    return value


def _write(path: Path | None, text: str) -> None:
    if path is None:
        return
    write_text_atomic(path, text)
    print(f"wrote {path}", file=sys.stderr)


def _write_json(path: Path | None, document: dict[str, Any]) -> None:
    if path is None:
        return
    kind = "scaling" if document.get("schema") == SCHEMAS["scaling"] else "bench"
    write_json(path, kind, document, indent=1)
    print(f"wrote {path}", file=sys.stderr)
