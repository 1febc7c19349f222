"""Course-style command line for the nonlinear problem (the course's ``nonlinear.py``)::

    python -m native.nonlinear DATA [--method M [M ...]] [--lm] [--max-iterations N]
                                    [--model {linear,bearing_range}] [--plot DIR] [--show]

Same positional argument and ``--method`` flag as the course script (default ``default``),
plus every solver of `native.solvers.registry.METHODS`. For each method it runs `gauss_newton` from
the course's initialization, prints the cost of every iteration, then one table over all
methods (time to convergence, factor nnz, final cost, RMSE against ground truth). Figures
only when asked: ``--plot DIR`` writes PNGs (before/after optimisation per method, and the
cost per iteration), ``--show`` opens them in windows.

The measurement model: ``--model`` if given, else the file's ``model`` key, else the file
name (``*nonlinear*`` is bearing-range); see `native.schema.dataset.resolve_model`. A linear file
also works: Gauss-Newton then converges in one step.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .course.initialization import initial_state
from .figures.summary import solve_table
from .schema.dataset import MODELS, Dataset, DatasetError, IterationRecord, Result, load
from .solvers.gauss_newton import GaussNewtonConfig, gauss_newton
from .solvers.registry import METHODS, ProblemTooLarge, SolverUnavailable

EXIT_OK, EXIT_NOT_CONVERGED, EXIT_BAD_INPUT = 0, 1, 2


def trace_table(result: Result) -> str:
    """Per-iteration lines of an iterative result: costs, step, damping, timings [ms]."""
    header = (
        f"{'iter':>4}  {'cost before':>18}  {'cost after':>18}  {'step [m]':>9}  "
        f"{'lambda':>8}  {'linearize [ms]':>14}  {'solve [ms]':>10}  status"
    )
    lines = [header, "-" * len(header)]
    for r in result.trace:
        damping = "-" if r.damping is None else f"{r.damping:.1e}"
        lines.append(
            f"{r.iteration:>4}  {r.cost_before:>18.10f}  {r.cost_after:>18.10f}  "
            f"{r.step_norm:>9.2e}  {damping:>8}  {_milliseconds(r, 'linearize'):>14}  "
            f"{_milliseconds(r, 'solve'):>10}  "
            f"{'accepted' if r.accepted else 'REJECTED (cost increase)'}"
        )
    return "\n".join(lines)


def _milliseconds(record: IterationRecord, phase: str) -> str:
    """A phase's time in ms, or ``-`` where the backend does not time it per iteration."""
    seconds = record.timings.get(phase)
    return "-" if seconds is None else f"{1e3 * seconds:.3f}"


def run_gauss_newton(
    dataset: Dataset,
    method: str,
    *,
    config: GaussNewtonConfig = GaussNewtonConfig(),  # noqa: B008  (frozen)
    repeats: int = 1,
) -> tuple[Result, list[float]]:
    """`gauss_newton` ``repeats`` times from the course initialization.

    Returns
    -------
    result : Result
        The last run's (all runs are identical but for their timings).
    seconds : list of float
        Time to convergence of each run, ``timings['total']`` [s].
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    seconds = []
    for _ in range(repeats):
        result = gauss_newton(dataset, method=method, config=config)
        seconds.append(float(result.timings["total"]))
    return result, seconds


def build_parser() -> argparse.ArgumentParser:
    """The course's flags plus Gauss-Newton and figure options."""
    parser = argparse.ArgumentParser(
        prog="python -m native.nonlinear",
        description="Nonlinear 2D SLAM by Gauss-Newton with the course's linear solvers.",
    )
    parser.add_argument("data", help="dataset .npz (course schema), e.g. 2d_nonlinear.npz")
    parser.add_argument(
        "--method",
        nargs="+",
        choices=METHODS,
        default=["default"],
        help="linear solver(s) for each Gauss-Newton step (default: default)",
    )
    parser.add_argument(
        "--model",
        choices=MODELS,
        default=None,
        help="measurement model; default: the file's 'model' key, else its name",
    )
    parser.add_argument("--lm", action="store_true", help="Levenberg-Marquardt damping")
    parser.add_argument(
        "--max-iterations",
        type=int,
        default=GaussNewtonConfig.max_iterations,
        help=f"most linear solves per method (default {GaussNewtonConfig.max_iterations})",
    )
    parser.add_argument(
        "--prior", choices=("unit", "odom"), default="unit", help="weight of the pose-0 prior"
    )
    parser.add_argument(
        "--drop-unobserved", action="store_true", help="drop landmarks no observation sees"
    )
    parser.add_argument("--plot", type=Path, default=None, metavar="DIR", help="write PNG figures")
    parser.add_argument("--show", action="store_true", help="open the figures in windows")
    return parser


def write_figures(
    dataset: Dataset,
    results: Sequence[Result],
    directory: Path,
    *,
    initial: np.ndarray | None = None,
) -> list[Path]:
    """Before/after per result and one cost-per-iteration figure in ``directory``.

    ``initial`` (n_cols,) is the common starting state; default the course initialization.
    Files: ``<dataset>_<gn|lm>_<method>_before_after.png`` and ``<dataset>_cost.png``.
    """
    from .figures.convergence import plot_before_after, plot_cost

    start = initial_state(dataset) if initial is None else initial
    paths = []
    for result in results:
        slug = result.method.replace("/", "_")
        paths.append(
            plot_before_after(
                dataset, start, result, directory / f"{dataset.name}_{slug}_before_after.png"
            )
        )
    paths.append(plot_cost(results, directory / f"{dataset.name}_cost.png"))
    return paths


def _show(dataset: Dataset, results: Sequence[Result]) -> None:
    import matplotlib.pyplot as plt

    from .figures.convergence import before_after_figure, cost_figure

    start = initial_state(dataset)
    for result in results:
        before_after_figure(dataset, start, result, figure=plt.figure(figsize=(13, 6)))
    cost_figure(results, figure=plt.figure(figsize=(12, 5)))
    plt.show()


def run(args: argparse.Namespace) -> int:
    """Solve, print, draw; returns the exit code (1 if some method did not converge)."""
    dataset = load(args.data, model=args.model, drop_unobserved=args.drop_unobserved)
    config = GaussNewtonConfig(max_iterations=args.max_iterations, lm=args.lm, prior=args.prior)
    print(f"{dataset.summary()} [model from {dataset.model_source}]")
    results = []
    for method in dict.fromkeys(args.method):
        print(f"Applying {method}")
        result = gauss_newton(dataset, method=method, config=config)
        print(trace_table(result))
        for note in result.notes:
            print(f"  {note}")
        results.append(result)
    seconds = {r.label: [r.timings["total"]] for r in results}
    print()
    print(solve_table(dataset, results, seconds).replace("solve time", "time to convergence"))
    if args.plot is not None:
        for path in write_figures(dataset, results, args.plot):
            print(f"wrote {path}")
    if args.show:
        _show(dataset, results)
    return EXIT_OK if all(r.converged for r in results) else EXIT_NOT_CONVERGED


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; known errors become one line on stderr and exit code 2."""
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except (DatasetError, SolverUnavailable, ProblemTooLarge, ValueError) as exc:
        print(f"nonlinear: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    raise SystemExit(main())
