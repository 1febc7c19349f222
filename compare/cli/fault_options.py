"""The fault options of ``slam-xcheck compare``: ``--inject FAULT``, ``--list-faults`` and
``--list-faults --separation DATA...`` (`compare.cli.compare` calls these).

::

    --inject FAULT            the fault must exist (`compare.faults.get_fault`) and apply to
                              every DATA (`refuse_inapplicable`): otherwise one line naming the
                              fault, the dataset and why, exit 2, before anything is solved
    --list-faults             the catalogue, each fault once with where it applies
    --list-faults --separation DATA... [--json FILE] [--methods M] [--prior P] [--format F]
                              every fault on every DATA it applies to, judged against GTSAM by
                              the agreement rule: the separation table
                              (`compare.faults.separation`); inapplicable pairs are rows

The ``--separation`` JSON is a ``compare`` document (`compare.cli.output`) whose
``separation`` list holds one `SeparationRow.to_json_dict` per row, with ``all_caught`` and
``baseline_agrees``; exit code 0 (a measurement, not a verdict).

Only `argparse` is imported at module level: ``compare --help`` loads no GTSAM.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from compare.errors import EXIT_OK, UsageError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--inject``, ``--list-faults``, ``--separation``."""
    parser.add_argument("--inject", metavar="FAULT", help="inject a fault into the native side")
    parser.add_argument("--list-faults", action="store_true", help="list the faults and exit")
    parser.add_argument(
        "--separation",
        action="store_true",
        help="with --list-faults: run every fault on every DATA it applies to and print its "
        "effect in the agreement rule's units (ratio to the tolerance)",
    )


def check_inject(args: argparse.Namespace) -> None:
    """``--inject``: a known fault (`UsageError` listing the catalogue otherwise); with
    ``--batch`` (course datasets only) a fault of the course's code."""
    if args.inject is None:
        return
    from compare.faults import get_fault
    from compare.faults.catalogue import FAMILY, VARIABLE_WORDS

    fault = get_fault(args.inject)  # an unknown name is a UsageError listing the known ones
    if args.batch is not None and fault.variables != "position":
        raise UsageError(
            f"fault {fault.name} does not apply to --batch {args.batch}: it is a mistake of "
            f"{FAMILY[fault.variables]} ({VARIABLE_WORDS[fault.variables]}), and a batch holds "
            "course datasets (robot positions without heading)"
        )


def course_fault(name: str | None) -> str | None:
    """``name`` if it is a fault of the course's code (a pose-graph fault does not apply to a
    .npz dataset: `refuse_inapplicable` refused that pair already)."""
    from compare.faults.catalogue import FAULTS

    return name if name in FAULTS and FAULTS[name].variables == "position" else None


def refuse_inapplicable(args: argparse.Namespace, npz: list[Path], graphs: list[Path]) -> None:
    """``--inject``: a `UsageError` (one line: the fault, the dataset, why) for the first
    dataset the fault cannot occur in, before anything is solved. Each file is read here
    once more than the run reads it (cheap beside solving it)."""
    if args.inject is None:
        return
    from compare.faults import check_applies, get_fault
    from compare.problem import course_problem
    from native.schema.dataset import load

    fault = get_fault(args.inject)
    for path in npz:
        dataset = load(path, args.model, drop_unobserved=args.drop_unobserved)
        check_applies(fault, course_problem(dataset, args.prior))
    if graphs:
        from compare.faults.pose_graph import check_applies as check_graph
        from native import io

        for path in graphs:
            check_graph(fault, io.read(path, args.format, ignore_tags=args.ignore_tags))


SEPARATION_EXCLUDES = (
    "inject",
    "batch",
    "report",
    "gtsam_configs",
    "all_gtsam",
    "reference",
    "lm",
    "max_iterations",
)
"""Options that do not go with ``--separation``: every fault runs the default pipeline of its
family against GTSAM's default configuration."""


def list_faults(args: argparse.Namespace) -> int:
    """``--list-faults``: the catalogue; with ``--separation DATA...`` the separation table
    of every fault on every dataset (`compare.faults.separation`), and ``--json``."""
    if not args.list_faults:
        raise UsageError(
            "--separation goes with --list-faults: slam-xcheck compare --list-faults "
            "--separation DATA..."
        )
    if not args.separation:
        if args.data:
            raise UsageError(
                "--list-faults takes no DATA (it lists the catalogue); --list-faults "
                "--separation DATA... measures the faults on them"
            )
        from compare.faults import catalogue_table

        print(catalogue_table())
        return EXIT_OK
    given = [n for n in SEPARATION_EXCLUDES if getattr(args, n, None) not in (None, False)]
    if given:
        raise UsageError(
            f"--{given[0].replace('_', '-')} does not go with --separation (every fault is run "
            "against GTSAM's default configuration)"
        )
    if not args.data:
        raise UsageError("--separation needs DATA: .npz datasets or pose-graph files")
    return _separation(args)


def _separation(args: argparse.Namespace) -> int:
    """The separation table of ``args.data``, printed (and ``--json``)."""
    from compare.bench.machine import pinned_blas_threads
    from compare.cli.compare import _methods, _progress
    from compare.cli.output import write_json
    from compare.cli.pose_graph_solve import POSE_GRAPH_SUFFIXES
    from compare.config import load_tolerances, parse_overrides
    from compare.faults import separation
    from native import io
    from native.schema.dataset import load

    tol = load_tolerances(overrides=parse_overrides(args.tol))
    methods = _methods(args.methods)
    rows: list[separation.SeparationRow] = []
    with pinned_blas_threads(args.blas_threads or None):
        for k, path in enumerate(args.data, 1):
            _progress(f"[{k}/{len(args.data)}] {Path(path).name}: separation ...")
            if args.format is not None or Path(path).suffix.lower() in POSE_GRAPH_SUFFIXES:
                graph = io.read(path, args.format, ignore_tags=args.ignore_tags)
                method = methods[0] if methods else separation.POSE_GRAPH_METHOD
                rows += separation.pose_graph_separation(graph, method=method, tol=tol)
            else:
                dataset = load(path, args.model, drop_unobserved=args.drop_unobserved)
                method = methods[0] if methods else separation.COURSE_METHOD
                rows += separation.course_separation(
                    dataset, method=method, prior=args.prior, tol=tol
                )
    print(separation.separation_table(rows))
    print()
    print(separation.separation_summary(rows))
    if args.json is not None:
        document = {"passed": True, "tolerances": tol.to_json_dict()}
        write_json(args.json, "compare", {**document, **separation.separation_json(rows)})
        print(f"wrote {args.json}")
    return EXIT_OK
