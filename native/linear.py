"""Linear SLAM end to end (build, solve, summarize), and the course's ``linear.py`` command.

Library::

    result, seconds = solve_linear(dataset, "lu_colamd", repeats=5)

Command, with the course's flags (positional data path, ``--method`` nargs+, ``--repeats``)::

    python -m native.linear DATA --method default pinv qr lu qr_colamd lu_colamd --repeats 1

prints the course's ``Applying <method>`` / ``<method> takes <t>s on average`` lines, then the
solve table (`native.figures.summary.solve_table`). Figures are written only with ``--plot DIR``;
windows open only with ``--show``. Bad input is one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .course.linear_system import PriorWeight, build_linear_system
from .schema.dataset import Dataset, DatasetError, Result, RunId, load
from .solvers.registry import METHODS, LinearSolution, ProblemTooLarge, SolverUnavailable, solve

FACTOR_OF = {"U": "LU of A^T A", "R": "QR of A", "L": "Cholesky of A^T A"}
"""What each factor name factorizes, for result notes and figure titles."""


def solve_linear(
    dataset: Dataset, method: str, *, repeats: int = 1, prior: PriorWeight = "unit"
) -> tuple[Result, list[float]]:
    """Build the whitened system and solve it ``repeats`` times with ``method``.

    Parameters
    ----------
    dataset : Dataset
        A linear dataset.
    method : str
        One of `native.solvers.registry.METHODS`.
    repeats : int
        Timed repetitions (>= 1) of build and solve; the estimate is the last one's.
    prior : {'unit', 'odom'}
        Weight of the prior on pose 0.

    Returns
    -------
    result : Result
        ``backend='native'``; ``cost = ||A x - b||^2``; ``timings`` are medians over the
        repeats of ``build``, ``normal_equations`` (if any), ``factorize`` (if separable),
        ``solve`` and ``total`` (build + solver) [s]; the factor and its nnz.
    seconds : list of float
        Solver time (everything after the build) of each repeat [s].

    Raises
    ------
    ValueError
        Unknown method, a non-linear dataset, ``repeats < 1``.
    SolverUnavailable, ProblemTooLarge
        From `native.solvers.registry.solve`.
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    if method not in METHODS:
        raise ValueError(f"unknown solver {method!r}; choose one of {', '.join(METHODS)}")
    phases: dict[str, list[float]] = {}
    seconds: list[float] = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        A, b = build_linear_system(dataset, prior=prior)
        t_build = time.perf_counter() - t0
        solution = solve(A, b, method)
        seconds.append(solution.seconds)
        for phase, value in {"build": t_build, **solution.timings}.items():
            phases.setdefault(phase, []).append(value)
        phases.setdefault("total", []).append(t_build + solution.seconds)
    notes: tuple[str, ...] = ()
    if solution.factor_name is not None:
        notes = (f"factor {solution.factor_name}: {FACTOR_OF[solution.factor_name]}",)
    timings = {phase: float(np.median(values)) for phase, values in phases.items()}
    return solution_result(dataset, method, (A, b), solution, timings, notes), seconds


def solution_result(
    dataset: Dataset,
    method: str,
    system: tuple[Any, np.ndarray],
    solution: LinearSolution,
    timings: Mapping[str, float],
    notes: tuple[str, ...] = (),
) -> Result:
    """A linear solve of ``system = (A (M, N), b (M,))`` as a native `Result`:
    ``cost = ||A x - b||²``, the estimate split by the dataset's layout, the solver's factor."""
    A, b = system
    residual = A @ solution.x - b
    trajectory, landmarks = dataset.layout.split(solution.x)
    return Result(
        run=RunId("native", method),
        model=dataset.model,
        trajectory=trajectory,
        landmarks=landmarks,
        cost=float(residual @ residual),
        timings=timings,
        factor=solution.factor,
        factor_nnz=solution.factor_nnz,
        notes=notes,
    )


@contextlib.contextmanager
def blas_threads(limit: int | None) -> Iterator[str]:
    """Limit numpy/scipy BLAS thread pools to ``limit`` (None: leave them) while inside.

    Yields a one-line description of the setting. Dense LAPACK (``pinv``) with OpenBLAS's
    default 2 threads on a busy 2-core machine ran 3x slower than with 1 here. Needs
    threadpoolctl; without it the pools are left alone and the line says so.
    """
    if limit is None:
        yield "BLAS threads: library default (not pinned)"
        return
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        yield "BLAS threads: library default (threadpoolctl not installed)"
        return
    with threadpool_limits(limits=limit):
        yield f"BLAS threads: {limit} (pinned with threadpoolctl)"


def build_parser() -> argparse.ArgumentParser:
    """The course ``linear.py`` flags, plus ``--plot``, ``--show``, ``--prior``."""
    parser = argparse.ArgumentParser(
        prog="python -m native.linear",
        description="Solve a linear 2D SLAM dataset with the course's solvers.",
    )
    parser.add_argument("data", type=Path, help="dataset .npz (course schema)")
    parser.add_argument(
        "--method",
        nargs="+",
        default=["default"],
        metavar="METHOD",
        help=f"one or more of: {', '.join(METHODS)} (default: default)",
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="Number of repeats in evaluating efficiency. Increase to ensure stability.",
    )
    parser.add_argument("--plot", type=Path, metavar="DIR", help="write PNG figures here")
    parser.add_argument("--show", action="store_true", help="also open the figures in windows")
    parser.add_argument(
        "--prior", choices=("unit", "odom"), default="unit", help="prior weight on pose 0"
    )
    parser.add_argument(
        "--drop-unobserved", action="store_true", help="drop landmarks no observation sees"
    )
    parser.add_argument(
        "--blas-threads",
        type=int,
        default=1,
        metavar="N",
        help="pin BLAS thread pools to N threads while timing (0: library default; default 1)",
    )
    return parser


def check_methods(methods: Sequence[str]) -> None:
    """Raise ValueError naming the first unknown method."""
    for method in methods:
        if method not in METHODS:
            raise ValueError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")


def figure_name(result: Result) -> str:
    """File name of a result's factor spy: ``spy_<backend>_<method>.png`` ('/' -> '_')."""
    return f"spy_{result.backend}_{result.method.replace('/', '_')}.png"


def write_figures(dataset: Dataset, results: Sequence[Result], directory: Path) -> list[Path]:
    """``estimate.png`` (all results) and one `figure_name` spy per factor in ``directory``."""
    from .figures.plots import plot_estimate, plot_factor_spy

    paths = [plot_estimate(dataset, results, directory / "estimate.png")]
    for result in results:
        if result.factor is not None:
            title = f"{result.label}: {result.notes[0] if result.notes else 'factor'}"
            paths.append(plot_factor_spy(result.factor, directory / figure_name(result), title))
    return paths


def show_figures(dataset: Dataset, results: Sequence[Result]) -> None:
    """Open the estimate and factor figures in windows; blocks until they are closed."""
    import matplotlib.pyplot as plt

    from .figures.plots import estimate_figure, factor_spy_figure

    estimate_figure(dataset, results, figure=plt.figure(figsize=(8, 7)))
    for result in results:
        if result.factor is not None:
            factor_spy_figure(result.factor, result.label, figure=plt.figure(figsize=(6, 6)))
    plt.show()


def main(argv: Sequence[str] | None = None) -> int:
    """Course-style entry point; returns the exit code."""
    from .figures.summary import solve_table

    args = build_parser().parse_args(argv)
    try:
        check_methods(args.method)
        if args.repeats < 1:
            raise ValueError(f"--repeats must be >= 1, got {args.repeats}")
        if args.blas_threads < 0:
            raise ValueError(f"--blas-threads must be >= 0, got {args.blas_threads}")
        dataset = load(args.data, drop_unobserved=args.drop_unobserved)
        if dataset.model != "linear":
            raise ValueError(
                f"{dataset.name} is a {dataset.model} dataset; this command solves the linear "
                "model (use slam-xcheck solve for Gauss-Newton)"
            )
        results, seconds = [], {}
        with blas_threads(args.blas_threads or None) as setting:
            print(setting)
            for method in args.method:
                print(f"Applying {method}")
                result, samples = solve_linear(
                    dataset, method, repeats=args.repeats, prior=args.prior
                )
                print(f"{method} takes {float(np.mean(samples))}s on average")
                results.append(result)
                seconds[result.label] = samples
    except (DatasetError, ValueError, SolverUnavailable, ProblemTooLarge) as exc:
        print(f"native.linear: error: {exc}", file=sys.stderr)
        return 2
    print()
    print(solve_table(dataset, results, seconds))
    if args.plot is not None:
        for path in write_figures(dataset, results, args.plot):
            print(f"wrote {path}")
    if args.show:
        show_figures(dataset, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
