"""``certify`` on files: read the graph and the estimate, certify, write what was asked."""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from native.schema.dataset import Dataset
from native.schema.pose_graph import PoseGraph

from ..errors import UsageError
from ..verify.options import VerifyOptions, load_problem
from .relaxation import not_applicable
from .report import pretty_str, to_json_dict
from .run import CertifyConfig, CertifyReport, certify_estimate


@dataclass(frozen=True)
class Outcome:
    """What the command prints and returns."""

    text: str
    """The report."""
    written: tuple[str, ...]
    """``wrote PATH`` lines."""
    exit_code: int
    """0 certified, 1 not."""


def certify_files(args: argparse.Namespace) -> Outcome:
    """``slam-xcheck certify`` after its arguments are checked (`compare.cli.certify`)."""
    options = VerifyOptions(format=args.format, ignore_tags=tuple(args.ignore_tags))
    problem = load_problem(args.graph, options)
    if isinstance(problem, Dataset):
        if args.output is not None or args.report is not None:
            what = "--output" if args.output is not None else "--report"
            raise UsageError(
                f"{what}: certify writes pose-graph estimates and reports; a course file's "
                "optimum is written by solve --output, its report by compare --report"
            )
        outcome = _course(problem, args)
        if args.json is not None:
            from ..cli.output import write_json

            verdict = "globally optimal" if outcome.exit_code == 0 else "not optimal"
            write_json(
                args.json,
                "certify",
                {
                    "problem": problem.name,
                    "verdict": verdict,
                    "reason": outcome.text.splitlines()[-1],
                },
            )
            return replace(outcome, written=(*outcome.written, f"wrote {args.json}"))
        return outcome
    reason = not_applicable(problem)
    if reason is not None:
        raise UsageError(f"not applicable to {problem.name}: {reason}")
    fmt = _output_format(args, problem)
    poses, landmarks, label, rounding = _estimate(problem, args)
    timings: dict[str, float] = {}
    if args.verbose:
        timings["gauss_newton"] = _gauss_newton_seconds(problem, args.convention)
    config = CertifyConfig(convention=args.convention, max_rank=args.max_rank)
    report = certify_estimate(
        problem, poses, landmarks, config, label=label, rounding=rounding, progress=_progress
    )
    report = replace(report, timings={**report.timings, **timings})
    text = pretty_str(report, verbose=args.verbose)
    return Outcome(text, _write(args, problem, report, text, fmt), report.exit_code)


def _output_format(args: argparse.Namespace, graph: PoseGraph) -> str | None:
    """The ``--output`` format: ``--output-format``, else the suffix (a g2o graph's output
    without one: g2o), checked before any work."""
    if args.output is None:
        return None
    from ..verify.output import pose_graph_format

    fmt = args.output_format
    if fmt is None and graph.source_format == "g2o" and not args.output.suffix:
        fmt = "g2o"  # the input's format for a name without a suffix
    return pose_graph_format(args.output, fmt, graph)


def _estimate(
    graph: PoseGraph, args: argparse.Namespace
) -> tuple[np.ndarray, np.ndarray, str, np.ndarray | None]:
    """The estimate's poses, landmarks, label and rounding: the file, else native's own
    optimum (full precision)."""
    if args.estimate is not None:
        from native.io.estimates import match, read_estimate

        matched = match(graph, read_estimate(args.estimate, args.estimate_format), args.match)
        return matched.poses, matched.landmarks, str(args.estimate), matched.rounding
    from native.pose_graph.solver import PoseGraphSolverConfig, solve_pose_graph

    from ..verify.pose_graph import start_values

    _progress(f"solving {graph.name} natively (LM from the {args.initial} start)")
    start = start_values(graph, args.initial)
    config = PoseGraphSolverConfig(optimizer="lm", convention=args.convention, max_iterations=300)
    run = solve_pose_graph(graph, config, initial=start)
    return run.poses, run.landmarks, f"native {run.label} from the {args.initial} start", None


def _progress(message: str) -> None:
    print(f"slam-xcheck certify: {message}", file=sys.stderr, flush=True)


def _gauss_newton_seconds(graph: PoseGraph, convention: str) -> float:
    """Seconds of one native Gauss-Newton solve of ``graph`` from its start (``--verbose``)."""
    from native.pose_graph.solver import PoseGraphSolverConfig, solve_pose_graph

    t0 = time.perf_counter()
    solve_pose_graph(graph, PoseGraphSolverConfig(optimizer="gn", convention=convention))  # type: ignore[arg-type]
    return time.perf_counter() - t0


def _write(
    args: argparse.Namespace, graph: PoseGraph, report: CertifyReport, text: str, fmt: str | None
) -> tuple[str, ...]:
    from ..cli.output import finite, report_folder, with_schema, write_json

    written = []
    document = to_json_dict(report)
    if args.output is not None and fmt is not None:
        from ..verify.output import write_pose_graph_estimate

        poses, landmarks = report.best
        write_pose_graph_estimate(args.output, fmt, graph, poses, landmarks)  # type: ignore[arg-type]
        what = "the lower chi2 found" if report.lower_found else "the estimate (nothing lower)"
        written.append(f"wrote {args.output}: {what}")
    if args.json is not None:
        write_json(args.json, "certify", document)
        written.append(f"wrote {args.json}")
    if args.report is not None:
        with report_folder(args.report) as folder:
            (folder / "certify.txt").write_text(text + "\n", encoding="utf-8")
            body = json.dumps(finite(with_schema("certify", document)), indent=2, allow_nan=False)
            (folder / "certify.json").write_text(body + "\n", encoding="utf-8")
            from .figures import trajectories_figure

            trajectories_figure(report, folder / "certify.png")
        written.append(f"wrote {args.report}")
    return tuple(written)


def _course(dataset: Dataset, args: argparse.Namespace) -> Outcome:
    """A course dataset: convex (linear) or not covered (bearing-range)."""
    if dataset.model != "linear":
        raise UsageError(
            f"not applicable to {dataset.name}: the course's {dataset.model} model has "
            "range measurements, which have no SE-Sync-style relaxation"
        )
    line = (
        "globally optimal: linear least squares (the course's linear model is convex: its "
        "one stationary point is the global optimum)"
    )
    if args.estimate is None:
        return Outcome(line, (), 0)
    from ..verify import verify_files

    report = verify_files(dataset, Path(args.estimate), VerifyOptions())
    if report.optimal:
        return Outcome(f"{report.pretty_str()}\n{line}; the estimate is that optimum", (), 0)
    return Outcome(
        f"{report.pretty_str()}\nnot optimal: linear least squares is convex, and the "
        "estimate is not its optimum",
        (),
        1,
    )


def certify_for_verify(
    problem: PoseGraph | Dataset, estimate: Path, options: VerifyOptions
) -> CertifyReport | str:
    """``verify --certify``: the certificate of the estimate ``verify`` judged (its file's
    rounding as its resolution), or the one line of a convex course model; `UsageError`
    where it is not applicable."""
    from native.io.estimates import match, read_estimate

    if isinstance(problem, Dataset):
        if problem.model != "linear":
            raise UsageError(
                f"--certify: not applicable to {problem.name}: the course's {problem.model} "
                "model has range measurements, which have no SE-Sync-style relaxation"
            )
        return "globally optimal: linear least squares (convex): optimal is global here"
    reason = not_applicable(problem)
    if reason is not None:
        raise UsageError(f"--certify: not applicable to {problem.name}: {reason}")
    matched = match(problem, read_estimate(estimate, options.estimate_format), options.match)
    config = CertifyConfig(convention=options.convention)
    return certify_estimate(
        problem,
        matched.poses,
        matched.landmarks,
        config,
        label=str(estimate),
        rounding=matched.rounding,
    )
