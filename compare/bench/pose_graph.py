"""End-to-end benchmark of planar pose graphs, native against GTSAM, side by side in one run.

Each (file, backend) runs in a fresh child process, so that its peak RSS is its own: read the
file, build, solve to convergence from the same start (the file's vertices, else chained
odometry). GTSAM's best configuration is the faster of Gauss-Newton with COLAMD and METIS
(multifrontal Cholesky), run two ways: built from our reading (``gtsam``, Python
factor construction) and GTSAM alone (``gtsam_loader``: ``readG2o``/``load2D``, a prior,
its optimizer, C++ throughout); native uses CHOLMOD. ``victoria_park.txt`` diverges under
Gauss-Newton from its chained start, so both run ``--victoria-iterations`` LM iterations
there and the chi2 they reached is printed. Also the readers' speed (lines/s) against
GTSAM's own loaders on the same files.

    .venv/bin/python -m compare.bench.pose_graph [--repeats K] [--files NAME...]

Figures depend on the machine and its load; the ratios are measured side by side.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import resource
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # imported in the child processes only
    import gtsam

REPO = Path(__file__).resolve().parents[2]
PUBLIC = Path(os.environ.get("SLAM_XCHECK_PUBLIC_DATA", REPO.parent / "shared" / "data" / "public"))
FILES = {
    # name: (format, ignore_tags)
    "intel-freiburg.g2o": ("g2o", ()),
    "manhattan-sesync.g2o": ("g2o", ()),
    "w10000.graph": ("gtsam", ("EQUIV",)),
    "victoria_park.txt": ("gtsam", ()),
}


def locate(name: str) -> Path:
    """Public file or gtsam example."""
    if (PUBLIC / name).is_file():
        return PUBLIC / name
    import gtsam

    return Path(gtsam.findExampleDataFile(name))


def _run(job: tuple[str, str, str, str, int]) -> dict[str, object]:
    """One end-to-end run in this (child) process: the modules each side needs are imported
    and the file located before the clock starts, as for `_run_gtsam_loader`."""
    name, path, backend, variant, lm_iterations = job
    if backend == "gtsam_loader":
        return _run_gtsam_loader(name, path, variant, lm_iterations)
    from native import io
    from native.pose_graph.solver import PoseGraphSolverConfig, solve_pose_graph

    if backend == "native":
        import sksparse.cholmod  # noqa: F401  (CHOLMOD's import, otherwise on the clock)
    else:
        from slam_gtsam.pose_graph import PoseGraphGtsamConfig, solve_pose_graph_gtsam

    fmt, ignore = FILES[name]
    lm = name == "victoria_park.txt"
    t0 = time.perf_counter()
    graph = io.read(Path(path), fmt, ignore_tags=ignore)
    t_read = time.perf_counter() - t0
    if backend == "native":
        config = PoseGraphSolverConfig(
            optimizer="lm" if lm else "gn",
            method=variant,
            max_iterations=lm_iterations if lm else 100,
        )
        result = solve_pose_graph(graph, config)
    else:
        config_g = PoseGraphGtsamConfig(
            optimizer="lm" if lm else "gn",
            ordering=variant,
            max_iterations=lm_iterations if lm else 100,
        )
        result = solve_pose_graph_gtsam(graph, config_g)
    total = time.perf_counter() - t0
    return {
        "read": t_read,
        "solve": total - t_read,
        "total": total,
        "iterations": result.iterations,
        "cost": result.cost,
        "converged": result.converged,
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def _run_gtsam_loader(name: str, path: str, ordering: str, lm_iterations: int) -> dict[str, object]:
    """GTSAM alone: its own loader, a prior on the first pose, its optimizer (C++ throughout)."""
    import gtsam

    fmt, _ = FILES[name]
    t0 = time.perf_counter()
    graph, values = gtsam.readG2o(path, False) if fmt == "g2o" else gtsam.load2D(path)
    t_read = time.perf_counter() - t0
    keys = values.keys()
    first = min(int(k) for k in keys if gtsam.Symbol(k).chr() == 0)
    graph.add(
        gtsam.PriorFactorPose2(
            first, values.atPose2(first), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)
        )
    )
    lm = name == "victoria_park.txt"
    optimizer: gtsam.NonlinearOptimizer
    if lm:
        lm_params = gtsam.LevenbergMarquardtParams()
        _stopping(lm_params, lm_iterations, 0.0, ordering)
        optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, lm_params)
    else:
        gn_params = gtsam.GaussNewtonParams()
        _stopping(gn_params, 100, 1e-14, ordering)
        optimizer = gtsam.GaussNewtonOptimizer(graph, values, gn_params)
    result = optimizer.optimize()
    total = time.perf_counter() - t0
    return {
        "read": t_read,
        "solve": total - t_read,
        "total": total,
        "iterations": optimizer.iterations(),
        "cost": 2.0 * graph.error(result),
        "converged": True,
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def _read_speed(name: str) -> tuple[float, float, int]:
    """Seconds of our reader and of GTSAM's loader on one file, and its line count."""
    import gtsam

    from native import io

    fmt, ignore = FILES[name]
    path = locate(name)
    n_lines = sum(1 for _ in path.open())
    t0 = time.perf_counter()
    io.read(path, fmt, ignore_tags=ignore)
    t1 = time.perf_counter()
    if fmt == "g2o":
        gtsam.readG2o(str(path), False)
    else:
        gtsam.load2D(str(path))
    return t1 - t0, time.perf_counter() - t1, n_lines


def _stopping(
    params: gtsam.NonlinearOptimizerParams, iterations: int, relative: float, ordering: str
) -> None:
    params.setMaxIterations(iterations)
    params.setRelativeErrorTol(relative)
    params.setAbsoluteErrorTol(0.0)
    params.setOrderingType(ordering.upper())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1, help="runs per configuration (min kept)")
    parser.add_argument("--files", nargs="*", default=list(FILES), choices=list(FILES))
    parser.add_argument("--victoria-iterations", type=int, default=30)
    args = parser.parse_args(argv)
    ctx = multiprocessing.get_context("spawn")
    print("| file | backend | config | read s | solve s | total s | it | chi2 | peak MB |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in args.files:
        path = str(locate(name))
        best: dict[str, tuple[str, dict[str, object]]] = {}
        configs = [
            (backend, variant)
            for backend, variants in (
                ("native", ("cholmod",)),
                ("gtsam", ("colamd", "metis")),
                ("gtsam_loader", ("colamd", "metis")),
            )
            for variant in variants
        ]
        # repeats interleaved across configurations, so that a change of machine load
        # during the run does not favour one side
        runs: dict[tuple[str, str], list[dict[str, object]]] = {c: [] for c in configs}
        for _ in range(args.repeats):
            for backend, variant in configs:
                with ctx.Pool(1) as pool:
                    job = (name, path, backend, variant, args.victoria_iterations)
                    runs[(backend, variant)].append(pool.apply(_run, (job,)))
        for (backend, variant), done in runs.items():
            run = min(done, key=lambda r: float(r["total"]))  # type: ignore[arg-type]
            print(
                f"| {name} | {backend} | {variant} | {run['read']:.3f} | {run['solve']:.3f} | "
                f"{run['total']:.3f} | {run['iterations']} | {run['cost']:.10g} | "
                f"{run['peak_mb']:.0f} |",
                flush=True,
            )
            side = "native" if backend == "native" else "gtsam"
            if side not in best or float(run["total"]) < float(best[side][1]["total"]):  # type: ignore[arg-type]
                best[side] = (f"{backend} {variant}", run)
        ratio = float(best["gtsam"][1]["total"]) / float(best["native"][1]["total"])  # type: ignore[arg-type]
        print(f"| {name} | GTSAM best ({best['gtsam'][0]}) / native | | | | {ratio:.2f}x | | | |")
    print("\n| file | lines | ours s | GTSAM loader s | ours lines/s | GTSAM lines/s |")
    print("|---|---|---|---|---|---|")
    for name in args.files:
        with ctx.Pool(1) as pool:
            ours, theirs, n = pool.apply(_read_speed, (name,))
        print(f"| {name} | {n} | {ours:.3f} | {theirs:.3f} | {n / ours:.0f} | {n / theirs:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
