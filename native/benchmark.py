"""Benchmark of the native linear pipeline on ``2d_linear`` (issue 2's performance section).

::

    python -m native.benchmark [DATA] [--repeats K] [--methods M ...] [--skip-course-build]
                               [--nonlinear DATA]

In one run: `build_linear_system` against a course-style build (a dense ``np.zeros((M, N))``
filled per measurement in a Python loop, then converted to CSR — written here only, as the
baseline; 1.9 GB and seconds on ``2d_linear``, so it runs once), the ratio, and each
solver's phases (normal equations, factorization, triangular solve; QR split into SPQR's
factorization and the back substitution), median over K repeats, with BLAS thread pools
pinned to one thread (threadpoolctl). Ends with the issue's targets, met or not. Then the
end-to-end rows (load, build, solve: `native.linear.solve_linear` on a fresh load) and, on
the bearing-range file (``--nonlinear``, default ``2d_nonlinear.npz`` beside DATA), Gauss-Newton
to convergence per solver with its phases, and `scipy.optimize.least_squares` (trust region,
sparse Jacobian) from the same start, the alternative a user would pick.

DATA defaults to ``$SLAM_XCHECK_COURSE_DATA/2d_linear.npz``, else
``../shared/data/course/2d_linear.npz`` beside the repository.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse

from .course.linear_system import build_linear_system
from .linear import blas_threads
from .schema.dataset import Dataset, DatasetError, Result, load
from .solvers.direct import available_memory_bytes
from .solvers.registry import METHODS, ProblemTooLarge, SolverUnavailable, available_methods, solve

REPO = Path(__file__).resolve().parents[1]

BUILD_SPEEDUP_TARGET = 200.0
"""Native build must be at least this many times faster than the course-style build."""
BUILD_SECONDS_TARGET = 0.010
"""Native build of ``2d_linear`` under 10 ms."""
LU_COLAMD_SECONDS_TARGET = 0.050
"""``lu_colamd`` solve phase on ``2d_linear`` under 50 ms."""
DENSE_MEMORY_MARGIN = 0.5
"""The course-style build runs only if its dense M x N array needs less than this fraction
of the available memory."""


def default_data_path() -> Path:
    """``$SLAM_XCHECK_COURSE_DATA/2d_linear.npz``, else the shared course folder."""
    env = os.environ.get("SLAM_XCHECK_COURSE_DATA")
    folder = Path(env) if env else REPO.parent / "shared" / "data" / "course"
    return folder / "2d_linear.npz"


def course_style_build(dataset: Dataset) -> tuple[scipy.sparse.csr_array, np.ndarray]:
    """The baseline: a dense ``(M, N)`` array filled one measurement at a time, then CSR.

    As in the course starter code: ``Sigma^{-1/2}`` from ``scipy.linalg.sqrtm``, then a
    Python loop over odometry and over observations.
    """
    n_p = dataset.n_poses
    M, N = dataset.n_rows, dataset.n_cols
    A = np.zeros((M, N))
    b = np.zeros(M)
    sqrt_inv_odom = np.linalg.inv(scipy.linalg.sqrtm(dataset.sigma_odom).real)
    sqrt_inv_obs = np.linalg.inv(scipy.linalg.sqrtm(dataset.sigma_landmark).real)
    A[0:2, 0:2] = np.eye(2)
    for t in range(dataset.n_odometry):
        row = 2 + 2 * t
        A[row : row + 2, 2 * t : 2 * t + 2] = -sqrt_inv_odom
        A[row : row + 2, 2 * t + 2 : 2 * t + 4] = sqrt_inv_odom
        b[row : row + 2] = sqrt_inv_odom @ dataset.odom[t]
    for k in range(dataset.n_observations):
        row = 2 * n_p + 2 * k
        i, j = int(dataset.pose_idx[k]), int(dataset.landmark_idx[k])
        A[row : row + 2, 2 * i : 2 * i + 2] = -sqrt_inv_obs
        A[row : row + 2, 2 * (n_p + j) : 2 * (n_p + j) + 2] = sqrt_inv_obs
        b[row : row + 2] = sqrt_inv_obs @ dataset.measurements[k]
    return scipy.sparse.csr_array(A), b


@dataclass(frozen=True)
class Timing:
    """Repeated measurement of one piece of work."""

    median: float
    """Median wall-clock time [s]."""
    minimum: float
    """Fastest wall-clock time [s]: the least disturbed run on a shared machine."""
    cpu: float
    """Median CPU time of this process [s]; below ``median`` when other processes took the
    cores."""

    def text(self) -> str:
        """``median 5.1 ms, min 4.8 ms, cpu 5.0 ms``."""
        return (
            f"median {self.median * 1e3:.2f} ms, min {self.minimum * 1e3:.2f} ms, "
            f"cpu {self.cpu * 1e3:.2f} ms"
        )


def time_repeats(fn: Callable[[], object], repeats: int) -> Timing:
    """Wall-clock and CPU time of ``fn()`` over ``repeats`` calls."""
    wall, cpu = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return Timing(float(np.median(wall)), float(np.min(wall)), float(np.median(cpu)))


def _verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def _load_average() -> str:
    """The 1/5/15-minute load averages (timings are noisy when they exceed the cores)."""
    try:
        one, five, fifteen = os.getloadavg()
    except OSError:
        return "unknown"
    return f"{one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


def _blas_lines() -> list[str]:
    """numpy/scipy BLAS libraries as threadpoolctl sees them, one line each."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return ["BLAS: threadpoolctl not installed"]
    lines = []
    for info in threadpool_info():
        lines.append(
            f"BLAS pool: {info.get('internal_api')} {info.get('version')} "
            f"threads={info.get('num_threads')} ({Path(info.get('filepath', '')).name})"
        )
    return lines


def benchmark_build(dataset: Dataset, repeats: int, course_build: bool) -> list[str]:
    """Report lines for the native vs course-style build."""
    native = time_repeats(lambda: build_linear_system(dataset), repeats)
    lines = [
        f"build_linear_system: {native.text()} over {repeats} repeats "
        f"(A {dataset.n_rows} x {dataset.n_cols})",
        f"  target build < {BUILD_SECONDS_TARGET * 1e3:.0f} ms: median "
        f"{_verdict(native.median < BUILD_SECONDS_TARGET)}, min "
        f"{_verdict(native.minimum < BUILD_SECONDS_TARGET)}",
    ]
    if not course_build:
        lines.append("course-style build: skipped (--skip-course-build)")
        return lines
    dense_bytes = 8 * dataset.n_rows * dataset.n_cols
    available = available_memory_bytes()
    if available is not None and dense_bytes > DENSE_MEMORY_MARGIN * available:
        lines.append(
            f"course-style build: skipped, its dense A needs {dense_bytes / 1e9:.2f} GB of "
            f"{available / 1e9:.2f} GB available"
        )
        return lines
    t0 = time.perf_counter()
    A_course, b_course = course_style_build(dataset)
    course_seconds = time.perf_counter() - t0
    A, b = build_linear_system(dataset)
    same = (
        A.shape == A_course.shape
        and abs(A - A_course).max() <= 1e-9 * abs(A).max()
        and np.allclose(b, b_course, rtol=1e-12, atol=1e-12)
    )
    speedup = course_seconds / native.median
    lines.append(
        f"course-style dense build: {course_seconds:.3f} s once (dense A {dense_bytes / 1e9:.2f} "
        f"GB); same A and b: {same}"
    )
    lines.append(
        f"  speed-up native (median) vs course-style: {speedup:.0f}x "
        f"(target >= {BUILD_SPEEDUP_TARGET:.0f}x: {_verdict(speedup >= BUILD_SPEEDUP_TARGET)})"
    )
    return lines


def benchmark_solvers(dataset: Dataset, methods: Sequence[str], repeats: int) -> list[str]:
    """Report lines: per method, median seconds of each phase, the total's median, min and
    CPU time, and nnz of the factor."""
    A, b = build_linear_system(dataset)
    phases = ("normal_equations", "factorize", "solve")
    header = f"{'method':<18}" + "".join(f"{p:>18}" for p in phases)
    header += f"{'total median':>14}{'total min':>11}{'total cpu':>11}{'nnz(factor)':>13}"
    lines = ["solver phases [ms], medians over the repeats", header, "-" * len(header)]
    lu_colamd = None
    for method in methods:
        n = 1 if method == "pinv" else repeats
        solutions, cpu = [], []
        try:
            for _ in range(n):
                c0 = time.process_time()
                solutions.append(solve(A, b, method))
                cpu.append(time.process_time() - c0)
        except (SolverUnavailable, ProblemTooLarge) as exc:
            lines.append(f"{method:<18}skipped: {exc}")
            continue
        medians = [float(np.median([s.timings.get(p, np.nan) for s in solutions])) for p in phases]
        totals = [s.seconds for s in solutions]
        timing = Timing(float(np.median(totals)), float(np.min(totals)), float(np.median(cpu)))
        if method == "lu_colamd":
            lu_colamd = timing
        cells = "".join(f"{'-':>18}" if np.isnan(m) else f"{m * 1e3:>18.2f}" for m in medians)
        nnz = solutions[-1].factor_nnz
        lines.append(
            f"{method:<18}{cells}{timing.median * 1e3:>14.2f}{timing.minimum * 1e3:>11.2f}"
            f"{timing.cpu * 1e3:>11.2f}{'-' if nnz is None else nnz:>13}"
            + (" (1 repeat)" if n < repeats else "")
        )
    lines.append(
        "default: spsolve factorizes and solves in one call (timed as solve); qr*: factorize "
        "is SPQR's QR with Q^T b applied, solve the back substitution R x' = z and E"
    )
    if lu_colamd is not None:
        lines.append(
            f"target lu_colamd < {LU_COLAMD_SECONDS_TARGET * 1e3:.0f} ms: "
            f"median {lu_colamd.median * 1e3:.1f} ms "
            f"{_verdict(lu_colamd.median < LU_COLAMD_SECONDS_TARGET)}, "
            f"min {lu_colamd.minimum * 1e3:.1f} ms "
            f"{_verdict(lu_colamd.minimum < LU_COLAMD_SECONDS_TARGET)}"
        )
    return lines


GN_METHODS: tuple[str, ...] = ("cholmod", "lu_colamd", "qr_colamd")
"""Linear solvers of the Gauss-Newton rows: the fastest, the course's, and QR."""

END_TO_END_METHODS: tuple[str, ...] = ("cholmod", "lu_colamd")
"""Solvers of the end-to-end (load, build, solve) rows of the linear dataset."""


def _collect(out: list[Any], fn: Callable[[], Any]) -> Callable[[], None]:
    """``fn`` as a timed call that keeps its result in ``out``."""

    def run() -> None:
        out.append(fn())

    return run


def _solve_fresh(solve_linear: Callable[..., Any], path: Path, method: str) -> Any:
    """Load ``path`` and solve it: one end-to-end run."""
    return solve_linear(load(path), method)


def benchmark_gauss_newton(dataset: Dataset, methods: Sequence[str], repeats: int) -> list[str]:
    """Report lines: Gauss-Newton to convergence from the odometry start, per solver, and
    `scipy.optimize.least_squares` (``trf`` with the sparse Jacobian and ``lsmr``, and with
    the dense Jacobian and ``exact``) from the same start, with its ``ftol``/``xtol``/``gtol``
    set to `GaussNewtonConfig`'s tolerances."""
    from .course.initialization import initial_state

    x0 = initial_state(dataset)
    header = (
        f"{'method':<22}{'iterations':>11}{'median':>10}{'min':>10}{'cpu':>10}"
        f"{'per iter':>10}{'structure':>11}{'linearize':>11}{'solve':>10}{'cost':>10}"
    )
    lines = [f"Gauss-Newton on {dataset.name} [ms], from the odometry start", header]
    lines.append("-" * len(header))
    reference = None
    for method in methods:
        line, state = _gauss_newton_line(dataset, x0, method, repeats)
        lines.append(line)
        reference = state if reference is None else reference
    lines += _least_squares_lines(dataset, x0, reference, max(1, repeats // 5))
    lines.append(
        "structure: the fixed pattern of AᵀA (once per run); linearize: the start's; the "
        "trial point's linearization is timed as cost and reused as the next iterate's"
    )
    return lines


def _gauss_newton_line(
    dataset: Dataset, x0: np.ndarray, method: str, repeats: int
) -> tuple[str, np.ndarray | None]:
    """One report line of `gauss_newton` with ``method`` from ``x0`` (``repeats`` timed runs
    after a warm-up, median phases) and its final state; a ``skipped`` line and None when
    the method cannot run."""
    from .solvers.gauss_newton import gauss_newton

    try:
        results: list[Result] = []
        run = partial(gauss_newton, dataset, method=method, initial=x0)
        # the first call warms the caches up and is dropped below
        timing = time_repeats(_collect(results, run), repeats + 1)
    except (SolverUnavailable, ProblemTooLarge) as exc:
        return f"{method:<22}skipped: {exc}", None
    result = results[-1]
    phases = {
        p: float(np.median([r.timings.get(p, 0.0) for r in results[1:]]))
        for p in ("structure", "linearize", "solve", "cost")
    }
    line = (
        f"{'gn/' + method:<22}{result.iterations:>11}{timing.median * 1e3:>10.2f}"
        f"{timing.minimum * 1e3:>10.2f}{timing.cpu * 1e3:>10.2f}"
        f"{timing.median / max(result.iterations, 1) * 1e3:>10.3f}"
        + "".join(f"{phases[p] * 1e3:>11.2f}" for p in ("structure", "linearize"))
        + "".join(f"{phases[p] * 1e3:>10.2f}" for p in ("solve", "cost"))
    )
    return line, result.state


def _least_squares_lines(
    dataset: Dataset, x0: np.ndarray, reference: np.ndarray | None, n_ls: int
) -> list[str]:
    """Report lines of `scipy.optimize.least_squares` (``trf``; ``lsmr`` on the sparse
    Jacobian, ``exact`` on the dense one) from ``x0`` with `GaussNewtonConfig`'s tolerances,
    ``n_ls`` timed runs each, and the largest distance to Gauss-Newton's ``reference``."""
    import scipy.optimize

    from .course.linearization import linearize, whitened_residual
    from .solvers.gauss_newton import GaussNewtonConfig

    config = GaussNewtonConfig()

    def residual(x: np.ndarray) -> np.ndarray:
        return -whitened_residual(dataset, x)

    def sparse_jacobian(x: np.ndarray) -> Any:
        return linearize(dataset, x)[0]

    def dense_jacobian(x: np.ndarray) -> np.ndarray:
        return linearize(dataset, x)[0].toarray()

    jacobians: tuple[tuple[str, Callable[[np.ndarray], Any]], ...] = (
        ("lsmr", sparse_jacobian),
        ("exact", dense_jacobian),  # dense, SVD-based trust-region steps
    )
    lines = []
    for solver, jac in jacobians:
        fits: list[Any] = []
        fit_once = partial(
            scipy.optimize.least_squares,
            residual,
            x0,
            jac=jac,
            method="trf",
            tr_solver=solver,
            ftol=config.cost_tolerance,
            xtol=config.step_tolerance,
            gtol=config.gradient_tolerance,
        )
        timing = time_repeats(_collect(fits, fit_once), n_ls)
        fit = fits[-1]
        gap = (
            "" if reference is None else f"; max |x - x_gn| {np.abs(fit.x - reference).max():.1e} m"
        )
        lines.append(
            f"{'least_squares ' + solver:<22}{fit.nfev:>11}{timing.median * 1e3:>10.2f}"
            f"{timing.minimum * 1e3:>10.2f}{timing.cpu * 1e3:>10.2f}   (scipy trf; iterations = "
            f"function evaluations, {n_ls} repeats; cost {2.0 * fit.cost:.10g}{gap})"
        )
    return lines


def benchmark_end_to_end(path: Path, methods: Sequence[str], repeats: int) -> list[str]:
    """Report lines: load the file, build the linear system, solve it; per solver."""
    from .linear import solve_linear

    lines = [f"end to end on {path.name} (load -> build -> solve) [ms]"]
    for method in methods:
        try:
            timing = time_repeats(partial(_solve_fresh, solve_linear, path, method), repeats)
        except (SolverUnavailable, ProblemTooLarge) as exc:
            lines.append(f"  {method:<12}skipped: {exc}")
            continue
        lines.append(f"  {method:<12}{timing.text()}")
    load_timing = time_repeats(partial(load, path), repeats)
    lines.append(f"  {'load alone':<12}{load_timing.text()}")
    return lines


def build_parser() -> argparse.ArgumentParser:
    """Options of the benchmark."""
    parser = argparse.ArgumentParser(
        prog="python -m native.benchmark", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("data", nargs="?", type=Path, help="dataset (default: 2d_linear)")
    parser.add_argument("--repeats", type=int, default=10, help="repeats per measurement")
    parser.add_argument(
        "--methods",
        nargs="+",
        metavar="M",
        help=f"solvers to time (default: all available of {', '.join(METHODS)})",
    )
    parser.add_argument(
        "--skip-course-build", action="store_true", help="do not run the slow dense baseline"
    )
    parser.add_argument(
        "--blas-threads", type=int, default=1, metavar="N", help="BLAS threads (0: default)"
    )
    parser.add_argument(
        "--nonlinear",
        type=Path,
        metavar="DATA",
        help="bearing-range dataset of the Gauss-Newton rows (default: 2d_nonlinear beside "
        "the linear one; skipped when absent)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print the report; returns the exit code."""
    args = build_parser().parse_args(argv)
    path = args.data if args.data is not None else default_data_path()
    try:
        if args.repeats < 1:
            raise ValueError(f"--repeats must be >= 1, got {args.repeats}")
        methods = list(args.methods) if args.methods else list(available_methods())
        unknown = [m for m in methods if m not in METHODS]
        if unknown:
            raise ValueError(f"unknown method {unknown[0]!r}; choose from {', '.join(METHODS)}")
        dataset = load(path)
        if dataset.model != "linear":
            raise ValueError(f"{path}: the benchmark needs a linear dataset")
        nonlinear_path = args.nonlinear or path.with_name("2d_nonlinear.npz")
        nonlinear = None
        if args.nonlinear is not None or nonlinear_path.is_file():
            nonlinear = load(nonlinear_path)
            if nonlinear.model != "bearing_range":
                raise ValueError(f"{nonlinear_path}: --nonlinear needs a bearing-range dataset")
    except (DatasetError, ValueError) as exc:
        print(f"native.benchmark: error: {exc}", file=sys.stderr)
        return 2
    # Load the optional libraries first, so threadpoolctl sees their pools too.
    for name in ("sparseqr", "sksparse.cholmod"):
        with contextlib.suppress(ImportError, OSError):
            importlib.import_module(name)
    with blas_threads(args.blas_threads or None) as setting:
        print(dataset.summary())
        print(setting)
        print(f"load average before: {_load_average()}")
        for line in _blas_lines():
            print(line)
        print()
        for line in benchmark_build(dataset, args.repeats, not args.skip_course_build):
            print(line, flush=True)
        print()
        for line in benchmark_solvers(dataset, methods, args.repeats):
            print(line, flush=True)
        print()
        e2e = [m for m in END_TO_END_METHODS if m in methods]
        for line in benchmark_end_to_end(path, e2e, args.repeats):
            print(line, flush=True)
        if nonlinear is not None:
            print()
            gn = [m for m in GN_METHODS if m in methods]
            for line in benchmark_gauss_newton(nonlinear, gn, args.repeats):
                print(line, flush=True)
        print(f"load average after: {_load_average()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
