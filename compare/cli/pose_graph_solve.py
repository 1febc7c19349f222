"""``slam-xcheck solve`` on planar pose-graph files: g2o, TORO, iSAM or GTSAM text formats.

::

    slam-xcheck solve FILE [--format g2o|toro|isam|gtsam] [--ignore-tags T ...]
                      [--gauge prior|fixed] [--convention gtsam|g2o] [--initial file|chordal]
                      [--method M ...] [--lm] [--max-iterations N]
                      [--backend gtsam [--optimizer gn|lm|dogleg ...] [--ordering ...]
                       [--linear-solver ...]] [--json FILE] [--plot DIR]
                      [--output FILE [--output-format g2o|tum|poses|npz]]
                      [--ground-truth FILE [--delta N]]

A ``DATA`` ending in ``.g2o``, ``.graph`` or ``.txt``, or any ``--format``, selects this
path (`is_pose_graph`).
The format is inferred only from a ``.g2o`` suffix (`native.io`). Native results are
Gauss-Newton (``--lm``: Levenberg-Marquardt) with each ``--method`` as the linear solver;
GTSAM results one per optimizer x ordering x linear solver. Both start from the same
values: the file's vertices (chained odometry without them) or ``--initial chordal``.
``--output FILE`` writes the first result's estimate atomically in the format of
``--output-format`` or the suffix (``.g2o`` with the problem's edges, ``.tum``, ``.txt`` = ``id
x y theta``, ``.npz``), every float by ``repr``; it is checked (folder, writability, what the
format can hold) before any solving. ``--ground-truth FILE`` (a TUM trajectory or a
ground-truth graph in ``--format``) prints ATE/RPE per run (`compare.verify.output`).
``--plot DIR`` writes ``<name>_poses.png``: every estimate with heading arrows, landmarks,
loop closures, and the start.

JSON output (``--json FILE``)::

    {
      "dataset": {"name", "path", "format", "n_poses", "n_landmarks", "n_relative_pose",
                  "n_landmark_xy", "n_bearing_range", "gauge", "notes"},
      "results": [                     # PoseGraphEstimate.to_json_dict(), one per run
        {"backend", "method", "cost",  # chi2 = sum ||R e||^2 = 2 GTSAM error
         "initial_cost", "iterations", "converged", "timings", "notes", "trace",
         "poses": [[x, y, theta], ...], "landmarks": [[x, y], ...],
         "trajectory": {               # with --ground-truth only (compare.verify.report)
           "ate_translation", "ate_rotation", "rpe_translation", "rpe_rotation":
               {"rmse", "mean", "median", "std", "min", "max", "n"},   # m, rad; full precision
           "delta"}}
      ]
    }
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import NumericalFailure
from . import EXIT_OK, UsageError, choices, estimate_options

if TYPE_CHECKING:
    import numpy as np

    from native.pose_graph.trajectory_metrics import TrajectoryErrors
    from native.schema.pose_graph import PoseGraph, PoseGraphEstimate

POSE_GRAPH_SUFFIXES = (".g2o", ".graph", ".txt")
"""Suffixes of the pose-graph files in circulation (g2o; TORO/GTSAM ``.graph``; iSAM and
GTSAM ``.txt``). Only ``.g2o`` also fixes the format; the others need ``--format``."""


def is_pose_graph(args: argparse.Namespace) -> bool:
    """Whether ``args.data`` is a pose-graph file: a ``--format``, or one of
    `POSE_GRAPH_SUFFIXES` (anything else goes to the course-schema loader and its errors)."""
    return args.format is not None or Path(args.data).suffix.lower() in POSE_GRAPH_SUFFIXES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The pose-graph options of ``slam-xcheck solve``, and the estimate options it shares
    with course files (``--output``, ``--ground-truth``: `compare.cli.estimate_options`)."""
    group = parser.add_argument_group("pose-graph files (g2o, TORO, iSAM, GTSAM)")
    group.add_argument(
        "--format",
        choices=choices.FORMATS,
        help="file format; inferred only from .g2o (EDGE2 is information in toro, "
        "square-root information in isam, covariance in gtsam)",
    )
    group.add_argument("--ignore-tags", nargs="+", default=(), metavar="T", help="tags to skip")
    group.add_argument("--gauge", choices=choices.GAUGES, default="prior", help="anchor of pose 0")
    group.add_argument(
        "--convention",
        choices=choices.CONVENTIONS,
        default="gtsam",
        help="relative-pose residual: GTSAM's Logmap or g2o's (x, y, theta) (native only)",
    )
    group.add_argument(
        "--initial",
        choices=choices.INITIALS,
        default="file",
        help="start: the file's vertices (else chained odometry), or chordal initialization",
    )
    estimate_options.add_output_arguments(parser)


def _start(graph: PoseGraph, initial: str) -> tuple[np.ndarray, np.ndarray]:
    from native.pose_graph.chordal import chordal_initialization
    from native.pose_graph.initialization import initial_values

    return chordal_initialization(graph) if initial == "chordal" else initial_values(graph)


def solve_all(graph: PoseGraph, args: argparse.Namespace) -> list[PoseGraphEstimate]:
    """Every run the arguments ask for, from one start."""
    from native.pose_graph.solver import PoseGraphSolverConfig, solve_pose_graph
    from native.solvers.registry import METHODS

    if args.max_iterations < 0:
        raise UsageError(f"--max-iterations must be >= 0, got {args.max_iterations}")
    start = _start(graph, args.initial)
    if args.backend == "native":
        methods = args.method or ["cholmod"]
        unknown = [m for m in methods if m not in METHODS]
        if unknown:
            raise UsageError(f"unknown method {unknown[0]!r}; choose from {', '.join(METHODS)}")
        return [
            solve_pose_graph(
                graph,
                PoseGraphSolverConfig(
                    optimizer="lm" if args.lm else "gn",
                    method=m,
                    convention=args.convention,
                    max_iterations=args.max_iterations,
                ),
                initial=start,
            )
            for m in methods
        ]
    import slam_gtsam

    optimizers = args.optimizer or ["gn"]
    if args.max_iterations == 0:
        raise UsageError(
            "--max-iterations 0 (the start written out) is a native run; GTSAM's "
            "optimizers take at least one iteration"
        )
    if "direct" in optimizers:
        raise UsageError("optimizer 'direct' solves the linear model only; use gn, lm or dogleg")
    return [
        slam_gtsam.solve_pose_graph_gtsam(
            graph,
            slam_gtsam.PoseGraphGtsamConfig(
                optimizer=o, ordering=r, linear_solver=s, max_iterations=args.max_iterations
            ),
            initial=start,
        )
        for o in optimizers
        for r in args.ordering
        for s in args.linear_solver
    ]


def to_json_document(
    graph: PoseGraph,
    results: list[PoseGraphEstimate],
    trajectories: list[TrajectoryErrors] | None = None,
) -> dict[str, Any]:
    """The ``--json`` document (module docstring); ``trajectories``: each run's ATE/RPE
    against ``--ground-truth``, written at full precision as ``trajectory``."""
    from ..verify.report import trajectory_json

    runs = [r.to_json_dict() for r in results]
    for run, errors in zip(runs, trajectories or [], strict=False):
        run["trajectory"] = trajectory_json(errors)
    return {
        "dataset": {
            "name": graph.name,
            "path": None if graph.path is None else str(graph.path),
            "format": graph.source_format,
            "n_poses": graph.n_poses,
            "n_landmarks": graph.n_landmarks,
            "n_relative_pose": graph.relative_pose.size,
            "n_landmark_xy": graph.landmark_xy.size,
            "n_bearing_range": graph.bearing_range.size,
            "gauge": graph.gauge,
            "notes": list(graph.notes),
        },
        "results": runs,
    }


def numerical_errors() -> tuple[type[BaseException], ...]:
    """What `numerical_failure` turns into exit code 4: a failed factorization, and GTSAM's
    failures on a validated graph (`slam_gtsam.GtsamError`) once slam_gtsam is imported."""
    import numpy as np

    errors: list[type[BaseException]] = [np.linalg.LinAlgError]
    gtsam_side = sys.modules.get("slam_gtsam")
    if gtsam_side is not None:
        errors.append(gtsam_side.GtsamError)
    return tuple(errors)


def numerical_failure(graph: PoseGraph, exc: BaseException) -> NumericalFailure:
    """A one-line `NumericalFailure` (exit code 4) for a factorization that failed on
    ``graph``: CHOLMOD or SuperLU found its normal equations not positive definite, or GTSAM
    raised (its one line, from `slam_gtsam.errors.describe_pose_graph`, already says what to
    try)."""
    import numpy as np

    message = " ".join(str(exc).split())
    if not isinstance(exc, np.linalg.LinAlgError):
        return NumericalFailure(message)
    return NumericalFailure(
        f"{graph.name}: {message}; Levenberg-Marquardt (--lm) damps them, and QR on A "
        "(--method qr_colamd) solves without forming them"
    )


def run(args: argparse.Namespace) -> int:
    """Read the file, solve it as asked, print one line per run, write JSON."""
    from ..verify import output as estimates_out
    from .output import write_json

    if args.convention != "gtsam" and args.backend == "gtsam":
        raise UsageError("--convention g2o is a native option (GTSAM's factors use its Logmap)")
    from native import io  # the readers load on use: ``compare`` imports this module too

    graph = io.read(args.data, args.format, ignore_tags=args.ignore_tags, gauge=args.gauge)
    out_format = None
    if getattr(args, "output", None) is not None:  # checked before any solving
        out_format = estimates_out.pose_graph_format(args.output, args.output_format, graph)
    print(graph.summary())
    for note in graph.notes:
        print(f"  {note}")
    if args.initial == "chordal":
        print("  start: chordal initialization (native.pose_graph.chordal), the same for every run")
    try:
        results = solve_all(graph, args)
    except numerical_errors() as exc:
        raise numerical_failure(graph, exc) from None
    for r in results:
        state = "converged" if r.converged else "NOT converged"
        print(
            f"{r.label}: chi2 {r.cost:.10g} (start {r.initial_cost:.6g}), {r.iterations} "
            f"iterations, {state}, {r.timings.get('total', float('nan')):.3f} s"
        )
        for note in r.notes:
            print(f"  {note}")
    trajectories = None
    if getattr(args, "output", None) is not None or getattr(args, "ground_truth", None):
        trajectories = estimates_out.pose_graph_outputs(args, graph, results, out_format)
    if args.plot is not None:
        from native.figures.pose_graph import write_pose_graph_figure

        start = _start(graph, args.initial)[0]
        figure = Path(args.plot) / f"{graph.name}_poses.png"
        print(f"wrote {write_pose_graph_figure(figure, graph, results, start)}")
    if args.json is not None:
        document = to_json_document(graph, results, trajectories)
        write_json(args.json, "solve_pose_graph", document, indent=1)
        print(f"wrote {args.json}")
    return EXIT_OK
