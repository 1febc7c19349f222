"""``slam-xcheck compare``: native against GTSAM on one or more datasets, with exit codes.

::

    slam-xcheck compare DATA... [--model M] [--json FILE] [--report DIR] [--tol NAME=VALUE ...]
                        [--inject FAULT] [--methods M ...]
                        [--gtsam-configs LABEL ... | --all-gtsam] [--reference LABEL]
                        [--prior unit|odom] [--marginals N] [--blas-threads N] [--verbose]
    slam-xcheck compare --batch SOURCE [--jobs N | --scheduler ADDRESS] [--force] [--quiet]
                        [--report DIR] [options above]
    slam-xcheck compare --list-faults [--separation DATA... [--json FILE] [--methods M]]

For each dataset runs `compare.checks.matrix.run_matrix` (with ``--inject``:
`compare.faults.inject`, the same matrix with the fault in every native run), prints its
agreement table and the diagnosis, and exits with::

    0   every check on every dataset agrees
    1   some check disagrees (with --inject: the fault was caught)
    2   bad input or usage (one line on stderr)

Default matrix: every installed native solver but those
`compare.checks.matrix.left_out_methods` names with a note (``pinv`` above `PINV_MAX_COLS`
columns, ``qr`` and ``qr_colamd`` where SPQR calls the reference BLAS; ``--methods ...``
runs them anyway) against the default GTSAM configuration; ``--all-gtsam`` runs every
configuration that applies to the model. Every tolerance is derived (docs/agreement.md):
``--tol`` and a ``[tool.slam-xcheck.tolerances]`` key are refused in one line.
Progress goes to stderr.

``--batch SOURCE`` (a folder of ``.npz``, a quoted glob, or a ``.toml`` sweep spec that
`native.simulate` expands: parameters × seeds) compares each dataset on Dask workers and
writes ``summary.csv``, ``summary.json``, ``report.md`` and ``reports/NAME/`` into
``--report DIR`` (default ``out/sweep``); see `compare.batch.sweep`.

Pose-graph files (``.g2o``, ``.graph``, ``.txt``; see ``--format``) run
`compare.checks.pose_graph.compare_pose_graph` instead: estimates, the per-factor
linearization at the start, the cost per iteration, the marginals of a sample and GTSAM's
own reading of the file (docs/compare-pose-graphs.md); ``--inject`` takes the pose-graph
faults of ``--list-faults`` there. A fault that does not apply to a dataset (a pose-graph
fault on a ``.npz``, a bearing fault on a linear dataset, a course fault on a pose graph) is
refused before any solving: one line naming the fault, the dataset and why, exit 2.
``--list-faults`` lists every fault once with where it applies; with ``--separation DATA...``
it runs each fault on each dataset it applies to and prints how far the faulty estimate lands
from GTSAM's in the agreement rule's units (`compare.faults.separation`; inapplicable pairs
are "not applicable" rows there, not errors). ``.npz`` datasets and pose graphs may be mixed:
both are printed, then one ``--json`` document (``datasets`` and ``pose_graphs``) and one
``--report``. ``--verbose`` prints each phase's seconds.

``slam-xcheck`` with no arguments runs the main job (`main_job_argv`): every ``data/*.npz``
of the project, the report written to ``out/report/report.md`` below the current directory.

JSON output (``--json FILE``)::

    {
      "passed": bool,                       # the exit code is 0 exactly when true
      "tolerances": {...},                  # compare.Tolerances fields
      "fault": null | {"name", "title", "mistake", "variables", "factors", "min_poses",
                "factor_kinds", "block", "models", "shows_when"},   # fault_json_dict
      "datasets": [
        {"name", "path", "model", "n_poses", "n_landmarks", "n_observations",
         "landmark_ids", "dropped_landmarks",       # the --drop-unobserved renumbering
         "n_rows", "n_cols", "seconds", "notes": [str],
         "matrix": MatrixResult.to_json_dict(),     # the figures of the printed table
         "diagnosis": Diagnosis.to_json_dict(),
         "fault_status": null | "detected" | "no effect" | "not applicable" | ...}
      ],
      "pose_graphs": [                        # with pose-graph files (schema
        PoseGraphComparison.to_json_dict()    # compare-pose-graph/1 without .npz ones):
      ]                                       # checks, timings, diagnosis, linearization
    }
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from compare.batch import add_compare_batch_arguments
from compare.cli import EXIT_DISAGREE, EXIT_OK, UsageError, choices, fault_options
from compare.tolerances import Tolerances

if TYPE_CHECKING:
    from compare.checks.pose_graph import PoseGraphComparison
    from compare.pipeline import DatasetComparison
    from native.schema.dataset import Dataset
    from native.solvers.gauss_newton import GaussNewtonConfig
    from slam_gtsam import GtsamConfig

REPO_DATA_DIR = Path(__file__).resolve().parents[2] / "data"
"""The project's own datasets (``data/*.npz``), compared by ``slam-xcheck`` with no arguments."""

DEFAULT_REPORT_DIR = Path("out") / "report"
"""Where ``slam-xcheck`` with no arguments writes its report (relative to the current
directory)."""


def main_job_argv() -> list[str]:
    """The command ``slam-xcheck`` runs when given no arguments::

    slam-xcheck compare data/*.npz --report out/report
    """
    files = sorted(str(p) for p in REPO_DATA_DIR.glob("*.npz"))
    return ["compare", *files, "--report", str(DEFAULT_REPORT_DIR)]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``slam-xcheck compare``."""
    parser.add_argument(
        "data",
        nargs="*",
        type=Path,
        metavar="DATA",
        help="dataset .npz files, or pose-graph files (.g2o, .graph, .txt; see --format)",
    )
    parser.add_argument(
        "--format",
        choices=choices.FORMATS,
        help="pose-graph file format (inferred only from .g2o); selects the pose-graph checks",
    )
    parser.add_argument(
        "--ignore-tags", nargs="+", default=(), metavar="T", help="pose-graph tags to skip"
    )
    parser.add_argument(
        "--model", choices=choices.MODELS, help="measurement model (default: per file)"
    )
    parser.add_argument(
        "--drop-unobserved", action="store_true", help="drop landmarks no observation sees"
    )
    parser.add_argument("--json", type=Path, metavar="FILE", help="write the figures as JSON")
    parser.add_argument("--report", type=Path, metavar="DIR", help="write report.md and PNGs")
    parser.add_argument(
        "--tol",
        nargs="+",
        action="extend",
        default=[],
        metavar="NAME=VALUE",
        help="refused: every tolerance is derived from the problem and the arithmetic "
        "(docs/agreement.md), there is nothing to override",
    )
    fault_options.add_arguments(parser)  # --inject, --list-faults, --separation
    parser.add_argument(
        "--methods",
        nargs="+",
        metavar="M",
        help="native solvers (default: every installed one; pinv only up to "
        f"{choices.PINV_MAX_COLS} columns, qr and qr_colamd not on the reference BLAS); any of "
        f"{', '.join(choices.METHODS)}",
    )
    configs = parser.add_mutually_exclusive_group()
    configs.add_argument(
        "--gtsam-configs",
        nargs="+",
        metavar="LABEL",
        help="GTSAM configurations as OPTIMIZER/ORDERING/LINEAR_SOLVER, e.g. "
        "gn/natural/sequential_qr; 'default' for the default (the default)",
    )
    configs.add_argument(
        "--all-gtsam", action="store_true", help="every GTSAM configuration of the model"
    )
    parser.add_argument(
        "--reference",
        metavar="LABEL",
        help="reference result (default: the first GTSAM configuration)",
    )
    parser.add_argument(
        "--prior", choices=("unit", "odom"), default="unit", help="prior weight on pose 0"
    )
    parser.add_argument(
        "--marginals",
        type=int,
        default=choices.MARGINAL_VARIABLES,
        metavar="N",
        help=f"compare marginals of up to N poses and N landmarks (0: skip; default "
        f"{choices.MARGINAL_VARIABLES}; pose graphs: up to 25)",
    )
    parser.add_argument(
        "--blas-threads",
        type=int,
        default=1,
        metavar="N",
        help="pin BLAS thread pools to N threads (0: library default; default 1)",
    )
    _add_iteration_arguments(parser)
    parser.add_argument("--verbose", "-v", action="store_true", help="print every check in full")
    add_compare_batch_arguments(parser)  # --batch SOURCE, --jobs, --scheduler, --force, --quiet


def _add_iteration_arguments(parser: argparse.ArgumentParser) -> None:
    """``--lm`` and ``--max-iterations``."""
    parser.add_argument(
        "--lm",
        action="store_true",
        help="Levenberg-Marquardt on both sides, damped alike (pose graphs, bearing-range): for "
        "graphs Gauss-Newton cannot solve from their start",
    )
    parser.add_argument(
        "--max-iterations",
        type=int,
        default=None,
        metavar="N",
        help="iteration budget of both sides (pose graphs, bearing-range; default 100, GTSAM's)",
    )
    parser.add_argument(
        "--no-certify",
        action="store_true",
        help="pose graphs: skip the global row (the certificate of native's optimum, "
        "docs/certificate.md)",
    )


def parse_gtsam_configs(labels: Sequence[str]) -> tuple[GtsamConfig, ...]:
    """``OPTIMIZER/ORDERING/LINEAR_SOLVER`` labels (or ``default``) as `GtsamConfig`s.

    Shorter labels keep the defaults of the missing parts (``lm`` = ``lm/colamd/
    multifrontal_cholesky``); ``default`` as the optimizer picks the model's default.

    Raises
    ------
    UsageError
        A part that is not a known choice (one line).
    """
    import slam_gtsam
    from slam_gtsam import GtsamConfig

    out = []
    for label in labels:
        parts = label.split("/")
        if len(parts) > 3 or not all(parts):
            raise UsageError(
                f"--gtsam-configs {label!r}: expected OPTIMIZER/ORDERING/LINEAR_SOLVER, "
                "e.g. gn/colamd/multifrontal_cholesky"
            )
        fields: dict[str, Any] = {}
        if parts[0] != "default":
            fields["optimizer"] = parts[0]
        if len(parts) > 1:
            fields["ordering"] = parts[1]
        if len(parts) > 2:
            fields["linear_solver"] = parts[2]
        try:
            out.append(GtsamConfig(**fields))
        except slam_gtsam.ConfigError as exc:
            raise UsageError(f"--gtsam-configs {label!r}: {exc}") from None
    return tuple(out)


def format_comparison(comparison: DatasetComparison, *, verbose: bool = False) -> str:
    """The printed block of one dataset: agreement table, notes, fault verdict, diagnosis."""
    text = comparison.matrix.pretty_str()
    summary, _, details = text.partition("\n\n")
    lines = [comparison.dataset.summary(), *summary.splitlines()]
    lines += [f"  note: {n}" for n in comparison.notes]
    if comparison.fault is not None and comparison.fault.matrix is not None:
        lines.append(f"  {comparison.fault.headline()}")
        lines.append(f"  mistake: {comparison.fault.fault.mistake}")
    lines += ["  " + line for line in comparison.diagnosis.pretty_str().splitlines()]
    if verbose:
        phases = ", ".join(f"{k} {v:.2f} s" for k, v in comparison.matrix.timings.items())
        lines.append(f"  time: {phases}; total {comparison.seconds:.2f} s")
    if verbose and details:
        lines += ["", details]
    return "\n".join(lines)


def to_json_document(
    comparisons: Sequence[DatasetComparison], tol: Tolerances, fault_name: str | None
) -> dict[str, Any]:
    """The ``--json`` document (fields in the module docstring)."""
    from compare.faults import fault_json_dict, get_fault

    return {
        "passed": all(c.matrix.passed for c in comparisons),
        "tolerances": tol.to_json_dict(),
        "fault": None if fault_name is None else fault_json_dict(get_fault(fault_name)),
        "datasets": [c.to_json_dict() for c in comparisons],
    }


def run(args: argparse.Namespace) -> int:
    """Compare every dataset, print, write JSON and the report; map to an exit code."""
    from compare.cli.output import report_folder
    from compare.cli.pose_graph_solve import POSE_GRAPH_SUFFIXES

    if args.list_faults or args.separation:
        return fault_options.list_faults(args)
    for option, values in (
        ("--tol", args.tol),
        ("--methods", args.methods),
        ("--gtsam-configs", args.gtsam_configs),
    ):
        swallowed = [v for v in values or () if v.endswith(".npz")]
        if swallowed:
            raise UsageError(
                f"{option} took the dataset {swallowed[0]!r} as one of its values; put the "
                f"DATA files before {option} (or end its list with --)"
            )
    fault_options.check_inject(args)
    if args.marginals < 0:
        raise UsageError(f"--marginals must be >= 0, got {args.marginals}")
    if args.batch is not None:
        return _batch(args)
    if not args.data:
        raise UsageError(
            "no DATA given: pass one or more .npz files (slam-xcheck with no arguments "
            f"compares {REPO_DATA_DIR}/*.npz)"
        )
    methods = _methods(args.methods)
    graphs = [
        p
        for p in args.data
        if args.format is not None or Path(p).suffix.lower() in POSE_GRAPH_SUFFIXES
    ]
    npz = [p for p in args.data if p not in graphs]
    fault_options.refuse_inapplicable(args, npz, graphs)
    if args.report is None:
        return _run_all(args, methods, npz, graphs, None)
    # A file where the folder should go, or a second writer, is refused before any work;
    # the report replaces the previous one whole, or not at all (Ctrl-C, an error).
    with report_folder(args.report) as folder:
        return _run_all(args, methods, npz, graphs, folder)


def _run_all(
    args: argparse.Namespace,
    methods: tuple[str, ...] | None,
    npz: list[Path],
    graphs: list[Path],
    report: Path | None,
) -> int:
    """The .npz datasets, then the pose graphs; one JSON document and one report for all
    (the report into ``report``, a temporary folder `report_folder` puts in place)."""
    from compare.cli.output import write_json
    from compare.config import load_tolerances, parse_overrides

    tol = load_tolerances(overrides=parse_overrides(args.tol))
    comparisons: list[Any] = []
    document: dict[str, Any] = {"passed": True, "tolerances": tol.to_json_dict()}
    schema = "compare"
    if npz:
        datasets = _compare(args, methods, npz, tol)
        comparisons += datasets
        document = to_json_document(datasets, tol, fault_options.course_fault(args.inject))
    if graphs:
        pose_graphs = _run_pose_graphs(args, methods, graphs, tol)
        comparisons += pose_graphs
        document["passed"] = document["passed"] and all(c.passed for c in pose_graphs)
        document["pose_graphs"] = [c.to_json_dict() for c in pose_graphs]
        schema = "compare" if npz else "compare_pose_graph"
    passed = all(c.matrix.passed for c in comparisons[: len(npz)]) and all(
        c.passed for c in comparisons[len(npz) :]
    )
    if args.json is not None:
        write_json(args.json, schema, document)
        print(f"wrote {args.json}")
    if report is not None:
        from compare.report import write_report  # matplotlib only when a report is asked for

        _progress(f"writing the report to {args.report} ...")
        command = "slam-xcheck " + " ".join(sys.argv[1:]) if sys.argv[1:] else None
        path = write_report(comparisons, report, tol=tol, command=command, progress=_progress)
        print(f"wrote {args.report / path.name}")
    return EXIT_OK if passed else EXIT_DISAGREE


def _compare(
    args: argparse.Namespace, methods: tuple[str, ...] | None, files: list[Path], tol: Tolerances
) -> list[DatasetComparison]:
    """The .npz comparison proper: each dataset's block printed, then the summary line."""
    import slam_gtsam
    from compare.bench.machine import pinned_blas_threads
    from compare.pipeline import NUMERICAL_ERRORS, compare_dataset, numerical_failure
    from native.schema.dataset import load

    explicit = parse_gtsam_configs(args.gtsam_configs) if args.gtsam_configs else None
    datasets = [load(p, args.model, drop_unobserved=args.drop_unobserved) for p in files]
    fault = fault_options.course_fault(args.inject)
    gn_config, explicit = _iterative_configs(args, datasets, explicit)

    comparisons: list[DatasetComparison] = []
    with pinned_blas_threads(args.blas_threads or None):
        for k, dataset in enumerate(datasets, 1):
            configs = slam_gtsam.configurations(dataset.model) if args.all_gtsam else explicit
            n_configs = 1 if configs is None else len(configs)
            _progress(
                f"[{k}/{len(datasets)}] {dataset.name}: comparing ({n_configs} GTSAM "
                f"configuration{'s' if n_configs != 1 else ''}) ..."
            )
            try:
                comparison = compare_dataset(
                    dataset,
                    methods=methods,
                    configs=configs,
                    tol=tol,
                    fault=fault,
                    reference=args.reference,
                    prior=args.prior,
                    marginal_variables=args.marginals or None,
                    notes=_default_notes(dataset, methods, args.reference, args.inject)
                    + _lm_notes(dataset, args),
                    gauss_newton_config=gn_config,
                )
            except NUMERICAL_ERRORS as exc:
                raise numerical_failure(dataset, exc, prior=args.prior) from None
            verdict = "agree" if comparison.matrix.passed else "DISAGREE"
            _progress(
                f"[{k}/{len(datasets)}] {dataset.name}: {verdict} ({comparison.seconds:.2f} s)"
            )
            comparisons.append(comparison)
            print(format_comparison(comparison, verbose=args.verbose))
            print()

    passed = all(c.matrix.passed for c in comparisons)
    n_bad = sum(not c.matrix.passed for c in comparisons)
    print(
        f"{len(comparisons)} dataset(s): "
        + ("everything agrees" if passed else f"{n_bad} disagree(s)")
        + ("" if fault is None else f" (fault {fault} injected)")
    )
    return comparisons


def _run_pose_graphs(
    args: argparse.Namespace, methods: tuple[str, ...] | None, files: list[Path], tol: Tolerances
) -> list[PoseGraphComparison]:
    """`compare.checks.pose_graph.compare_pose_graph` on every file (with ``--inject``, a
    pose-graph fault in the native side), each table printed, then the summary line."""
    from compare.checks.pose_graph import compare_pose_graph
    from compare.cli.pose_graph_solve import numerical_errors as pose_graph_numerical_errors
    from compare.cli.pose_graph_solve import numerical_failure as pose_graph_numerical_failure
    from compare.faults.pose_graph import fault_verdict, faulty_side, get_pose_graph_fault
    from native import io

    # A course fault on a pose graph was refused before any work
    # (`compare.cli.fault_options.refuse_inapplicable`).
    fault = None if args.inject is None else get_pose_graph_fault(args.inject)
    comparisons = []
    for k, path in enumerate(files, 1):
        graph = io.read(path, args.format, ignore_tags=args.ignore_tags)
        side = None if fault is None else faulty_side(fault, graph)  # refused before work
        _progress(f"[{k}/{len(files)}] {graph.name}: comparing ...")
        try:
            comparison = compare_pose_graph(
                graph,
                tol,
                methods or ("cholmod",),
                native=side,
                marginals=min(args.marginals, 25),
                optimizer="lm" if args.lm else "gn",
                max_iterations=_max_iterations(args),
                certify=False if args.no_certify else None,
            )
        except pose_graph_numerical_errors() as exc:
            raise pose_graph_numerical_failure(graph, exc) from None
        _progress(
            f"[{k}/{len(files)}] {graph.name}: "
            f"{'agree' if comparison.passed else 'DISAGREE'} ({comparison.seconds:.2f} s)"
        )
        comparisons.append(comparison)
        print(comparison.table())
        if fault is not None:
            print(f"  {fault_verdict(fault, comparison)}")
        if args.verbose:
            lin = comparison.linearization
            if lin is not None and not lin.passed:
                print("  " + lin.pretty_str().replace("\n", "\n  "))
            print(comparison.timing_str())
        print()
    passed = all(c.passed for c in comparisons)
    n_bad = sum(not c.passed for c in comparisons)
    n_diverged = sum(c.diverged for c in comparisons)
    print(
        f"{len(comparisons)} pose graph(s): "
        + ("everything agrees" if passed else f"{n_bad} disagree(s)")
        + (f" ({n_diverged}: Gauss-Newton diverges on both backends)" if n_diverged else "")
    )
    return comparisons


def _batch(args: argparse.Namespace) -> int:
    """``--batch SOURCE``: the options as `compare.batch.CompareOptions`, run by
    `compare.batch.dataset_batch`."""
    from compare.batch import CompareOptions, dataset_batch  # the sweep loads on use only
    from compare.config import load_tolerances, parse_overrides

    options = CompareOptions(
        model=args.model,
        drop_unobserved=args.drop_unobserved,
        methods=_methods(args.methods),
        configs=parse_gtsam_configs(args.gtsam_configs) if args.gtsam_configs else None,
        all_gtsam=args.all_gtsam,
        tol=load_tolerances(overrides=parse_overrides(args.tol)),
        fault=args.inject,
        reference=args.reference,
        prior=args.prior,
        marginal_variables=args.marginals or None,
    )
    return dataset_batch(args, options)


def _max_iterations(args: argparse.Namespace) -> int:
    """``--max-iterations`` (default 100, GTSAM's), checked."""
    n = 100 if args.max_iterations is None else args.max_iterations
    if n < 1:
        raise UsageError(f"--max-iterations must be >= 1, got {n}")
    return n


def _iterative_configs(
    args: argparse.Namespace, datasets: Sequence[Dataset], explicit: tuple[GtsamConfig, ...] | None
) -> tuple[GaussNewtonConfig | None, tuple[GtsamConfig, ...] | None]:
    """The native Gauss-Newton configuration and the GTSAM configurations of ``--lm`` /
    ``--max-iterations`` on .npz datasets (both None, None without them): with ``--lm`` and no
    ``--gtsam-configs``, GTSAM's ``lm`` is the reference."""
    if not args.lm and args.max_iterations is None:
        return None, explicit
    if any(d.model != "bearing_range" for d in datasets):
        raise UsageError(
            "--lm and --max-iterations apply to the bearing-range model and pose graphs (a "
            "linear dataset is solved in one step)"
        )
    from native.solvers.gauss_newton import GaussNewtonConfig
    from slam_gtsam import GtsamConfig

    n = _max_iterations(args)
    native = GaussNewtonConfig(max_iterations=n, lm=args.lm, prior=args.prior)
    if explicit is None:
        explicit = (GtsamConfig(optimizer="lm" if args.lm else "gn", max_iterations=n),)
    return native, tuple(replace(c, max_iterations=n) for c in explicit)


def _lm_notes(dataset: Dataset, args: argparse.Namespace) -> list[str]:
    """With ``--lm`` on a dataset: how the two sides' Levenberg-Marquardt compare."""
    if not args.lm:
        return []
    return [
        "--lm: native Levenberg-Marquardt against GTSAM's LevenbergMarquardtOptimizer, both "
        "from lambda 1e-5 by factor 10 up to 1e5, accepting on the gain ratio; the native "
        "lambda has a floor (1e-10) and a relative cost stopping rule that GTSAM's course "
        "configuration does not share, so the schedules differ: the optima are compared, "
        "not the iterations"
    ]


def _methods(requested: Sequence[str] | None) -> tuple[str, ...] | None:
    from native.solvers.registry import METHODS

    if requested is None:
        return None
    unknown = [m for m in requested if m not in METHODS]
    if unknown:
        raise UsageError(f"unknown method {unknown[0]!r}; choose from {', '.join(METHODS)}")
    return tuple(dict.fromkeys(requested))


def _default_notes(
    dataset: Dataset, methods: Sequence[str] | None, reference: str | None, fault: str | None
) -> list[str]:
    """Say so when the default matrix leaves a method out (`left_out_methods`), or a fault
    overrides --reference."""
    from compare.checks.matrix import left_out_methods

    notes = []
    if methods is None:
        notes += [
            f"{method} left out: {reason}; --methods ... {method} runs it"
            for method, reason in left_out_methods(dataset).items()
        ]
    if reference is not None and fault is not None:
        notes.append(
            f"--reference {reference} ignored: with --inject the faulty native side is judged "
            "against the first GTSAM configuration"
        )
    return notes


def _progress(message: str) -> None:
    print(f"slam-xcheck compare: {message}", file=sys.stderr, flush=True)
