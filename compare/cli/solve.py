"""``slam-xcheck solve``: solve one dataset with one or more methods and report them.

::

    slam-xcheck solve DATA --method M [M ...] [--repeats K] [--plot DIR] [--json FILE]
                      [--model linear|bearing_range] [--drop-unobserved] [--backend native]
                      [--prior unit|odom] [--blas-threads N] [--show]
                      [--gauss-newton] [--lm] [--max-iterations N]

A pose-graph file (g2o, TORO, iSAM, GTSAM text formats: ``.g2o``, ``.graph``, ``.txt``,
or any file with ``--format``) is read by `native.io` and solved by `compare.cli.pose_graph_solve`
(its own options and JSON document, documented there).

``--output FILE`` writes the first result's estimate atomically (course: ``.npz`` with ``x``,
``traj``, ``landmarks``; ``.npy``; ``.csv``), checked before any work;
``--ground-truth [FILE] [--delta N]`` prints ATE/RPE as evo computes them, against the
dataset's own ``gt_traj`` without FILE (`compare.verify.output`).

Prints the solve table (`native.figures.summary.solve_table`): per method the median/min/max solve
time over K repeats, nnz of the factor, the final cost and the RMSE of poses and landmarks
against ground truth. ``--plot DIR`` writes ``estimate.png`` and one
``spy_<backend>_<method>.png`` per factor; windows open only with ``--show``.

The model (``--model``, else the file's ``model`` key, else its name: ``*nonlinear*`` is
bearing-range) decides the algorithm: a bearing-range dataset is solved by Gauss-Newton
(`native.solvers.gauss_newton`, ``--lm`` for Levenberg-Marquardt), each ``--method`` being the
linear solver of every step; ``--gauss-newton`` runs a linear dataset through the same loop
(one step). Those results are ``gn/<method>`` (``lm/<method>``); their per-iteration trace
is printed, their seconds are the time to convergence, and ``--plot`` adds
``<name>_<gn|lm>_<method>_before_after.png`` and ``<name>_cost.png`` (cost per iteration).

JSON output (``--json FILE``)::

    {
      "dataset": {"name", "path", "model", "n_poses", "n_landmarks", "n_observations",
                  "landmark_ids",        # file index of each result landmark (--drop-unobserved)
                  "dropped_landmarks",   # file indices dropped as unobserved
                  "n_rows", "n_cols"},
      "repeats": K,
      "blas_threads": N or null,
      "results": [                      # one object per method, in the order asked
        {
          "backend": "native", "method": "lu_colamd", "model": "linear",
          "cost": float,                # sum of squared whitened residuals ||A x - b||^2
          "iterations": int, "converged": bool,
          "timings": {"build", "normal_equations", "factorize", "solve", "total"}: median s,
                                        # GN: {"linearize", "solve", "factorize", "cost",
                                        #      "total"} summed over the iterations of one run
          "factor_nnz": int or null,    # non-zeros of U (LU), R (QR) or L (Cholesky)
          "notes": [str],               # e.g. "factor U: LU of A^T A"; GN: stopping reason
          "trace": [{"iteration", "cost_before", "cost_after", "step_norm", "accepted",
                     "damping", "timings": {"linearize", "solve", "cost"}}],   # GN only
          "trajectory": [[x, y], ...],  # (n_poses, 2) [m]
          "landmarks": [[x, y], ...],   # (n_landmarks, 2) [m]
          "seconds": {"median", "min", "max", "samples": [...]},   # solve time per repeat
          "rmse_poses": float, "rmse_landmarks": float              # vs ground truth [m]
        }
      ]
    }

Unknown methods, missing optional solvers (`native.solvers.registry.SolverUnavailable`), ``pinv`` on
a problem too large (`native.solvers.registry.ProblemTooLarge`) and bad files are one line on stderr
and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from compare.cli import EXIT_OK, UsageError, choices, pose_graph_solve

if TYPE_CHECKING:
    import slam_gtsam
    from native.schema.dataset import Dataset, Result
    from native.solvers.gauss_newton import GaussNewtonConfig

BACKENDS = ("native", "gtsam")
"""Pipelines ``--backend`` accepts."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``slam-xcheck solve`` (names from `compare.cli.choices`: no heavy import)."""
    parser.add_argument(
        "data",
        type=Path,
        help="dataset .npz (course schema), or a pose-graph file (.g2o, or any with --format)",
    )
    parser.add_argument(
        "--method",
        nargs="+",
        default=None,
        metavar="M",
        help=f"native solvers, one or more of: {', '.join(choices.METHODS)} (default: lu_colamd)",
    )
    parser.add_argument("--repeats", type=int, default=1, metavar="K", help="timed repeats")
    parser.add_argument("--plot", type=Path, metavar="DIR", help="write PNG figures here")
    parser.add_argument("--json", type=Path, metavar="FILE", help="write results as JSON")
    parser.add_argument(
        "--model", choices=choices.MODELS, help="measurement model (default: from the file)"
    )
    parser.add_argument(
        "--drop-unobserved", action="store_true", help="drop landmarks no observation sees"
    )
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="native",
        help="pipeline: native (numpy/scipy, --method) or gtsam (factor graph, --optimizer, "
        "--ordering, --linear-solver; one result per combination)",
    )
    parser.add_argument(
        "--optimizer",
        nargs="+",
        choices=choices.GTSAM_OPTIMIZERS,
        metavar="OPT",
        help="GTSAM optimizers: direct (linear model: eliminate once), gn, lm, dogleg "
        "(default: direct for linear, gn for bearing-range)",
    )
    parser.add_argument(
        "--ordering",
        nargs="+",
        choices=choices.GTSAM_ORDERINGS,
        default=["colamd"],
        metavar="ORD",
        help=f"GTSAM elimination orderings: {', '.join(choices.GTSAM_ORDERINGS)} (default colamd)",
    )
    parser.add_argument(
        "--linear-solver",
        nargs="+",
        choices=choices.GTSAM_LINEAR_SOLVERS,
        default=["multifrontal_cholesky"],
        metavar="LS",
        help=f"GTSAM linear solvers: {', '.join(choices.GTSAM_LINEAR_SOLVERS)} "
        "(default multifrontal_cholesky)",
    )
    parser.add_argument(
        "--prior", choices=("unit", "odom"), default="unit", help="prior weight on pose 0"
    )
    parser.add_argument(
        "--blas-threads",
        type=int,
        default=1,
        metavar="N",
        help="pin BLAS thread pools to N threads while timing (0: library default; default 1)",
    )
    parser.add_argument("--show", action="store_true", help="also open the figures in windows")
    parser.add_argument(
        "--gauss-newton",
        action="store_true",
        help="solve a linear dataset by Gauss-Newton too (bearing-range always is)",
    )
    parser.add_argument("--lm", action="store_true", help="Levenberg-Marquardt damping (GN)")
    parser.add_argument(
        "--max-iterations",
        type=int,
        default=choices.GAUSS_NEWTON_MAX_ITERATIONS,
        metavar="N",
        help=f"most Gauss-Newton steps (default {choices.GAUSS_NEWTON_MAX_ITERATIONS})",
    )
    pose_graph_solve.add_arguments(parser)


def solve_native(
    dataset: Dataset,
    method: str,
    repeats: int,
    prior: str = "unit",
    gn_config: GaussNewtonConfig | None = None,
) -> tuple[Result, list[float]]:
    """One native result and its per-repeat seconds: Gauss-Newton for a bearing-range
    dataset (or whenever ``gn_config`` is given), a direct linear solve otherwise."""
    from native.linear import solve_linear
    from native.nonlinear import run_gauss_newton
    from native.solvers.gauss_newton import GaussNewtonConfig

    if dataset.model == "bearing_range" or gn_config is not None:
        config = gn_config or GaussNewtonConfig(prior=prior)  # type: ignore[arg-type]
        return run_gauss_newton(dataset, method, config=config, repeats=repeats)
    return solve_linear(dataset, method, repeats=repeats, prior=prior)  # type: ignore[arg-type]


def gtsam_configs(args: argparse.Namespace, dataset: Dataset) -> list[slam_gtsam.GtsamConfig]:
    """Every combination of ``--optimizer`` x ``--ordering`` x ``--linear-solver``."""
    import slam_gtsam

    optimizers = args.optimizer or [None]
    configs = []
    for optimizer in optimizers:
        for ordering in args.ordering:
            for linear_solver in args.linear_solver:
                try:
                    config = slam_gtsam.GtsamConfig(
                        optimizer=optimizer,
                        ordering=ordering,
                        linear_solver=linear_solver,
                        prior=args.prior,
                        max_iterations=args.max_iterations,
                    ).resolved(dataset.model)
                except slam_gtsam.ConfigError as exc:
                    raise UsageError(str(exc)) from None
                configs.append(config)
    return configs


def solve_gtsam(
    dataset: Dataset, config: slam_gtsam.GtsamConfig, repeats: int
) -> tuple[Result, list[float]]:
    """One GTSAM result and the total seconds (build, linearize, optimize) of each repeat."""
    import slam_gtsam
    from compare.errors import NumericalFailure, about

    samples: list[float] = []
    result = None
    for _ in range(repeats):
        try:
            result = slam_gtsam.solve(dataset, config)
        except slam_gtsam.IndeterminantSystem as exc:  # a valid dataset: exit 4, not 2
            raise NumericalFailure(about(dataset.name, exc)) from None
        except slam_gtsam.GtsamError as exc:
            raise UsageError.about(dataset.name, exc) from None
        samples.append(float(result.timings["total"]))
    assert result is not None
    return result, samples


def solve_all(
    dataset: Dataset,
    methods: Sequence[str],
    *,
    backend: str,
    repeats: int,
    prior: str,
    gn_config: GaussNewtonConfig | None = None,
    configs: Sequence[slam_gtsam.GtsamConfig] = (),
) -> tuple[list[Result], dict[str, list[float]]]:
    """Every method (native) or configuration (gtsam) on one backend; results and repeat
    seconds keyed by `Result.label`."""
    results: list[Result] = []
    seconds: dict[str, list[float]] = {}
    if backend == "native":
        runs = [lambda m=m: solve_native(dataset, m, repeats, prior, gn_config) for m in methods]
    elif backend == "gtsam":
        runs = [lambda c=c: solve_gtsam(dataset, c, repeats) for c in configs]
    else:
        raise UsageError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    for run_one in runs:
        result, samples = run_one()
        results.append(result)
        seconds[result.label] = samples
    return results, seconds


def to_json_document(
    dataset: Dataset,
    results: Sequence[Result],
    seconds: dict[str, list[float]],
    *,
    repeats: int,
    blas_threads: int | None,
) -> dict[str, Any]:
    """The ``--json`` document (fields in the module docstring)."""
    from native.figures.summary import TimingStats, rmse

    entries = []
    for result in results:
        entry = result.to_json_dict()
        samples = seconds.get(result.label, [])
        stats = TimingStats.of(samples) if samples else None
        entry["seconds"] = {
            "median": None if stats is None else stats.median,
            "min": None if stats is None else stats.minimum,
            "max": None if stats is None else stats.maximum,
            "samples": [float(s) for s in samples],
        }
        entry["rmse_poses"] = rmse(result.trajectory, dataset.gt_traj)
        entry["rmse_landmarks"] = rmse(result.landmarks, dataset.gt_landmarks)
        entries.append(entry)
    return {
        "dataset": {
            "name": dataset.name,
            "path": None if dataset.path is None else str(dataset.path),
            "model": dataset.model,
            "n_poses": dataset.n_poses,
            "n_landmarks": dataset.n_landmarks,
            "n_observations": dataset.n_observations,
            **dataset.landmark_mapping(),
            "n_rows": dataset.n_rows,
            "n_cols": dataset.n_cols,
        },
        "repeats": repeats,
        "blas_threads": blas_threads,
        "results": entries,
    }


def run(args: argparse.Namespace) -> int:
    """Load, solve with each method, print the table, write figures and JSON."""
    from compare.verify import output as estimates_out

    estimates_out.check_output_path(args.output)
    if pose_graph_solve.is_pose_graph(args):  # before the course pipeline's imports
        return pose_graph_solve.run(args)
    if args.output is not None:
        estimates_out.check_course_output(args.output, args.output_format)
    from compare.bench.machine import pinned_blas_threads
    from compare.cli.output import write_json
    from compare.pipeline import NUMERICAL_ERRORS, numerical_failure
    from native.figures.summary import solve_table
    from native.linear import show_figures, write_figures
    from native.nonlinear import trace_table
    from native.nonlinear import write_figures as write_convergence_figures
    from native.schema.dataset import load
    from native.solvers.gauss_newton import GaussNewtonConfig
    from native.solvers.registry import ProblemTooLarge, SolverUnavailable

    _check_arguments(args)
    dataset = load(args.data, model=args.model, drop_unobserved=args.drop_unobserved)
    configs = gtsam_configs(args, dataset) if args.backend == "gtsam" else []
    gn_config = None
    if args.backend == "native" and (dataset.model == "bearing_range" or args.gauss_newton):
        try:
            gn_config = GaussNewtonConfig(
                max_iterations=args.max_iterations, lm=args.lm, prior=args.prior
            )
        except ValueError as exc:
            raise UsageError(str(exc).replace("max_iterations", "--max-iterations")) from None
    limit = args.blas_threads or None
    try:
        with pinned_blas_threads(limit):
            results, seconds = solve_all(
                dataset,
                args.method,
                backend=args.backend,
                repeats=args.repeats,
                prior=args.prior,
                gn_config=gn_config,
                configs=configs,
            )
    except (SolverUnavailable, ProblemTooLarge) as exc:
        raise UsageError(str(exc)) from None
    except NUMERICAL_ERRORS as exc:  # valid input, unreliable in double precision: exit 4
        raise numerical_failure(dataset, exc, prior=args.prior) from None
    warning = _conditioning_warning(dataset, args.method, args.prior, args.backend)
    if warning is not None:
        print(f"slam-xcheck solve: warning: {dataset.name}: {warning}", file=sys.stderr)
    threads = "library default" if limit is None else f"{limit} (threadpoolctl)"
    print(f"BLAS threads: {threads}")
    iterative = [r for r in results if r.trace]
    for result in iterative:
        print(f"{result.label}: {result.iterations} iteration(s), final cost {result.cost:.10g}")
        print(trace_table(result))
        print("\n".join(f"  {note}" for note in result.notes))
    print(solve_table(dataset, results, seconds))
    estimates_out.course_outputs(args, dataset, results)
    try:
        if args.plot is not None:
            paths = write_figures(dataset, results, args.plot)
            if iterative:
                paths += write_convergence_figures(dataset, iterative, args.plot)
            for path in paths:
                print(f"wrote {path}")
        if args.json is not None:
            document = to_json_document(
                dataset, results, seconds, repeats=args.repeats, blas_threads=limit
            )
            write_json(args.json, "solve", document, indent=1)
            print(f"wrote {args.json}")
    except OSError as exc:
        raise UsageError(
            f"cannot write {exc.filename or 'output'}: {exc.strerror or exc}"
        ) from None
    if args.show:
        show_figures(dataset, results)
    return EXIT_OK


def _check_arguments(args: argparse.Namespace) -> None:
    """The course pipeline's option checks (one-line `UsageError`s); ``--method`` defaults
    to lu_colamd."""
    if args.backend == "gtsam" and args.method is not None:
        raise UsageError(
            "--method picks native solvers; with --backend gtsam use --optimizer, --ordering "
            "and --linear-solver"
        )
    if args.backend == "native" and args.optimizer is not None:
        raise UsageError("--optimizer applies to --backend gtsam only")
    args.method = args.method or ["lu_colamd"]
    unknown = [m for m in args.method if m not in choices.METHODS]
    if unknown:
        raise UsageError(f"unknown method {unknown[0]!r}; choose from {', '.join(choices.METHODS)}")
    if args.repeats < 1:
        raise UsageError(f"--repeats must be >= 1, got {args.repeats}")
    if args.blas_threads < 0:
        raise UsageError(f"--blas-threads must be >= 0, got {args.blas_threads}")


def _conditioning_warning(
    dataset: Dataset, methods: Sequence[str], prior: str, backend: str
) -> str | None:
    """`native.solvers.conditioning.normal_equations_warning` when a normal-equation method ran
    natively (one sparse factorization and two Lanczos runs: ~0.2 s on ``2d_linear``)."""
    from compare.checks.matrix import start_point
    from native.course.linearization import linearize
    from native.solvers.conditioning import condition_number, normal_equations_warning
    from native.solvers.registry import SOLVERS

    # the methods that solve the normal equations AᵀA (they square cond(A))
    normal_equation_methods = {n for n, s in SOLVERS.items() if s.factorizes == "AtA"}
    if backend != "native" or not normal_equation_methods.intersection(methods):
        return None
    A, _ = linearize(dataset, start_point(dataset), prior=prior)  # type: ignore[arg-type]
    return normal_equations_warning(condition_number(A))
