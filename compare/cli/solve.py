"""``slam-xcheck solve``: solve one dataset with one or more methods and report them.

::

    slam-xcheck solve DATA --method M [M ...] [--repeats K] [--plot DIR] [--json FILE]
                      [--model linear|bearing_range] [--drop-unobserved] [--backend native]
                      [--prior unit|odom] [--blas-threads N] [--show]

Prints the solve table (`native.summary.solve_table`): per method the median/min/max solve
time over K repeats, nnz of the factor, the final cost and the RMSE of poses and landmarks
against ground truth. ``--plot DIR`` writes ``estimate.png`` and one
``spy_<backend>_<method>.png`` per factor; windows open only with ``--show``.

JSON output (``--json FILE``)::

    {
      "dataset": {"name", "path", "model", "n_poses", "n_landmarks", "n_observations",
                  "n_rows", "n_cols"},
      "repeats": K,
      "blas_threads": N or null,
      "results": [                      # one object per method, in the order asked
        {
          "backend": "native", "method": "lu_colamd", "model": "linear",
          "cost": float,                # sum of squared whitened residuals ||A x - b||^2
          "iterations": int, "converged": bool,
          "timings": {"build", "normal_equations", "factorize", "solve", "total"}: median s,
          "factor_nnz": int or null,    # non-zeros of U (LU), R (QR) or L (Cholesky)
          "notes": [str],               # e.g. "factor U: LU of A^T A"
          "trajectory": [[x, y], ...],  # (n_poses, 2) [m]
          "landmarks": [[x, y], ...],   # (n_landmarks, 2) [m]
          "seconds": {"median", "min", "max", "samples": [...]},   # solve time per repeat
          "rmse_poses": float, "rmse_landmarks": float              # vs ground truth [m]
        }
      ]
    }

Unknown methods, missing optional solvers (`native.solvers.SolverUnavailable`), ``pinv`` on
a problem too large (`native.solvers.ProblemTooLarge`) and bad files are one line on stderr
and exit code 2.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from compare.cli import EXIT_OK, UsageError
from compare.machine import pinned_blas_threads
from native.dataset import MODELS, Dataset, Result, load
from native.linear import show_figures, solve_linear, write_figures
from native.solvers import METHODS, ProblemTooLarge, SolverUnavailable
from native.summary import TimingStats, rmse, solve_table

BACKENDS = ("native",)
"""Pipelines ``--backend`` accepts."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``slam-xcheck solve``."""
    parser.add_argument("data", type=Path, help="dataset .npz (course schema)")
    parser.add_argument(
        "--method",
        nargs="+",
        default=["lu_colamd"],
        metavar="M",
        help=f"one or more of: {', '.join(METHODS)} (default: lu_colamd)",
    )
    parser.add_argument("--repeats", type=int, default=1, metavar="K", help="timed repeats")
    parser.add_argument("--plot", type=Path, metavar="DIR", help="write PNG figures here")
    parser.add_argument("--json", type=Path, metavar="FILE", help="write results as JSON")
    parser.add_argument(
        "--model", choices=MODELS, help="measurement model (default: from the file)"
    )
    parser.add_argument(
        "--drop-unobserved", action="store_true", help="drop landmarks no observation sees"
    )
    parser.add_argument("--backend", choices=BACKENDS, default="native", help="pipeline")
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


def solve_native(
    dataset: Dataset, method: str, repeats: int, prior: str = "unit"
) -> tuple[Result, list[float]]:
    """One native result and its per-repeat solve seconds, for either model."""
    if dataset.model == "bearing_range":
        raise UsageError(
            "the bearing-range model is solved by Gauss-Newton (native.gauss_newton), which "
            "`slam-xcheck solve` does not run yet; use a linear dataset"
        )
    return solve_linear(dataset, method, repeats=repeats, prior=prior)  # type: ignore[arg-type]


def solve_all(
    dataset: Dataset, methods: Sequence[str], *, backend: str, repeats: int, prior: str
) -> tuple[list[Result], dict[str, list[float]]]:
    """Every method on one backend; results and repeat seconds keyed by `Result.label`."""
    results: list[Result] = []
    seconds: dict[str, list[float]] = {}
    for method in methods:
        if backend == "native":
            result, samples = solve_native(dataset, method, repeats, prior)
        else:
            raise UsageError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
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
            "n_rows": dataset.n_rows,
            "n_cols": dataset.n_cols,
        },
        "repeats": repeats,
        "blas_threads": blas_threads,
        "results": entries,
    }


def run(args: argparse.Namespace) -> int:
    """Load, solve with each method, print the table, write figures and JSON."""
    unknown = [m for m in args.method if m not in METHODS]
    if unknown:
        raise UsageError(f"unknown method {unknown[0]!r}; choose from {', '.join(METHODS)}")
    if args.repeats < 1:
        raise UsageError(f"--repeats must be >= 1, got {args.repeats}")
    if args.blas_threads < 0:
        raise UsageError(f"--blas-threads must be >= 0, got {args.blas_threads}")
    dataset = load(args.data, model=args.model, drop_unobserved=args.drop_unobserved)
    limit = args.blas_threads or None
    try:
        with pinned_blas_threads(limit):
            results, seconds = solve_all(
                dataset,
                args.method,
                backend=args.backend,
                repeats=args.repeats,
                prior=args.prior,
            )
    except (SolverUnavailable, ProblemTooLarge) as exc:
        raise UsageError(str(exc)) from None
    except np.linalg.LinAlgError as exc:
        raise UsageError(f"{dataset.name}: {exc}") from None
    threads = "library default" if limit is None else f"{limit} (threadpoolctl)"
    print(f"BLAS threads: {threads}")
    print(solve_table(dataset, results, seconds))
    try:
        if args.plot is not None:
            for path in write_figures(dataset, results, args.plot):
                print(f"wrote {path}")
        if args.json is not None:
            document = to_json_document(
                dataset, results, seconds, repeats=args.repeats, blas_threads=limit
            )
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(document, indent=1) + "\n")
            print(f"wrote {args.json}")
    except OSError as exc:
        raise UsageError(
            f"cannot write {exc.filename or 'output'}: {exc.strerror or exc}"
        ) from None
    if args.show:
        show_figures(dataset, results)
    return EXIT_OK
