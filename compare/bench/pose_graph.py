"""End-to-end benchmark of planar pose graphs, native against GTSAM and g2o, side by side.

Each (file, backend) runs in a fresh child process, so that its peak RSS is its own: read the
file, build, solve to convergence from the same start (the file's vertices, else chained
odometry). GTSAM's best configuration is the faster of Gauss-Newton with COLAMD and METIS
(multifrontal Cholesky), run two ways: built from our reading (``gtsam``, Python
factor construction) and GTSAM alone (``gtsam_loader``: ``readG2o``/``load2D``, a prior,
its optimizer, C++ throughout); native uses CHOLMOD. ``victoria_park.txt`` diverges under
Gauss-Newton from its chained start, so both run ``--victoria-iterations`` LM iterations
there and the chi2 they reached is printed. Also the readers' speed (lines/s) against
GTSAM's own loaders on the same files.

The g2o column (`compare.bench.g2o`, PyPI ``g2opy``, the ``g2o`` extra) times real g2o:
its loader, `SparseOptimizer` with Gauss-Newton and the Eigen sparse Cholesky (the wheel
has no CHOLMOD), the first pose vertex fixed, against native in g2o's residual convention
(``native_g2o``: ``--convention g2o --gauge fixed``, CHOLMOD) from the same start, for the
Gauss-Newton steps native kept (a step that raises the cost ends native's run unkept; g2o
keeps every step it takes); their chi2 must agree (`compare.bench.g2o.CHI2_RTOL`). A file g2o
cannot load as it is (no vertices, another format) is written once as g2o with the start's
vertices (chained odometry where the file has none). Graphs with bearing-range factors have
no g2o column.

    .venv/bin/python -m compare.bench.pose_graph [--repeats K] [--files NAME...] [--whole-process]
    slam-xcheck bench FILE.g2o ...     (the same table for any pose-graph files)

Figures depend on the machine and its load; the ratios are measured side by side.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import resource
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .g2o import SOLVER, G2oUnavailable, chi2_agrees, g2o_file, g2o_module, has_vertices, run_g2o

if TYPE_CHECKING:  # imported in the child processes only
    import gtsam

REPO = Path(__file__).resolve().parents[2]
PUBLIC = Path(os.environ.get("SLAM_XCHECK_PUBLIC_DATA", REPO.parent / "shared" / "data" / "public"))
FILES = {
    # name: (format, ignore_tags)
    "intel-freiburg.g2o": ("g2o", ()),
    "intel-sesync.g2o": ("g2o", ()),
    "simulation-pose-pose.g2o": ("g2o", ()),
    "manhattan-sesync.g2o": ("g2o", ()),
    "w10000.graph": ("gtsam", ("EQUIV",)),
    "victoria_park.txt": ("gtsam", ()),
}
"""The files of the default run; any other ``.g2o`` file is read as g2o."""

LM_FILES = frozenset({"victoria_park.txt"})
"""Files that diverge under Gauss-Newton from their start: every side runs LM there."""

CONFIGS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("native", ("cholmod",)),
    ("gtsam", ("colamd", "metis")),
    ("gtsam_loader", ("colamd", "metis")),
    ("native_g2o", ("cholmod",)),
    ("g2o", (SOLVER,)),
)
"""(backend, variants) of every file: native and GTSAM in GTSAM's convention, native in
g2o's (``native_g2o``) and g2o itself, which runs as many iterations as ``native_g2o`` did."""


def file_spec(name: str) -> tuple[str, tuple[str, ...]]:
    """``(format, ignore_tags)`` of a file (a name or a path): from `FILES`, else g2o for a
    ``.g2o`` name."""
    name = Path(name).name
    if name in FILES:
        return FILES[name]
    if name.lower().endswith(".g2o"):
        return ("g2o", ())
    raise ValueError(
        f"{name}: not a known pose-graph file; give a .g2o file or one of {list(FILES)}"
    )


def locate(name: str) -> Path:
    """An existing path, a public file or a gtsam example."""
    if Path(name).is_file():
        return Path(name)
    if (PUBLIC / name).is_file():
        return PUBLIC / name
    import gtsam

    return Path(gtsam.findExampleDataFile(name))


def _run(job: tuple[str, str, str, str, int]) -> dict[str, object]:
    """One end-to-end run in this (child) process: the modules each side needs are imported
    and the file located before the clock starts, as for `_run_gtsam_loader`. The job's last
    entry is the LM iterations on `LM_FILES`, and g2o's iterations for ``g2o``."""
    name, path, backend, variant, iterations = job
    if backend == "gtsam_loader":
        return _run_gtsam_loader(name, path, variant, iterations)
    if backend == "g2o":
        return run_g2o(path, iterations)
    from native import io
    from native.pose_graph.solver import PoseGraphSolverConfig, solve_pose_graph

    if backend.startswith("native"):
        import sksparse.cholmod  # noqa: F401  (CHOLMOD's import, otherwise on the clock)
    else:
        from slam_gtsam.pose_graph import PoseGraphGtsamConfig, solve_pose_graph_gtsam

    fmt, ignore = file_spec(name)
    lm = Path(name).name in LM_FILES
    g2o_convention = backend == "native_g2o"
    t0 = time.perf_counter()
    graph = io.read(
        Path(path), fmt, ignore_tags=ignore, gauge="fixed" if g2o_convention else "prior"
    )
    t_read = time.perf_counter() - t0
    if backend.startswith("native"):
        config = PoseGraphSolverConfig(
            optimizer="lm" if lm else "gn",
            method=variant,
            convention="g2o" if g2o_convention else "gtsam",
            max_iterations=iterations if lm else 100,
        )
        result = solve_pose_graph(graph, config)
    else:
        config_g = PoseGraphGtsamConfig(
            optimizer="lm" if lm else "gn",
            ordering=variant,
            max_iterations=iterations if lm else 100,
        )
        result = solve_pose_graph_gtsam(graph, config_g)
    total = time.perf_counter() - t0
    return {
        "read": t_read,
        "solve": total - t_read,
        "total": total,
        "iterations": result.iterations,
        # steps kept: a Gauss-Newton step that raised the cost ends the run unkept
        "accepted": sum(record.accepted for record in result.trace),
        "initial_cost": result.initial_cost,
        "cost": result.cost,
        "converged": result.converged,
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def _run_gtsam_loader(name: str, path: str, ordering: str, lm_iterations: int) -> dict[str, object]:
    """GTSAM alone: its own loader, a prior on the first pose, its optimizer (C++ throughout)."""
    import gtsam

    fmt, _ = file_spec(name)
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
    lm = Path(name).name in LM_FILES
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

    fmt, ignore = file_spec(name)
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


Row = tuple[str, str, dict[str, object]]
"""(backend, variant, the fastest run of that configuration)."""


def bench_file(
    name: str, repeats: int, lm_iterations: int, folder: Path, ctx: Any
) -> tuple[list[Row], list[str]]:
    """Every configuration of `CONFIGS` on one file, ``repeats`` times interleaved, each run
    in a fresh child process; the fastest run of each, and notes (why g2o was not run)."""
    path = str(locate(name))
    notes: list[str] = []
    g2o_path = _g2o_input(name, Path(path), folder, notes)
    configs = [
        (backend, variant)
        for backend, variants in CONFIGS
        for variant in variants
        if not (backend == "g2o" and g2o_path is None)
    ]
    # repeats interleaved across configurations, so that a change of machine load during the
    # run does not favour one side; g2o runs as many iterations as native in its convention
    runs: dict[tuple[str, str], list[dict[str, object]]] = {c: [] for c in configs}
    for _ in range(repeats):
        for backend, variant in configs:
            n = lm_iterations
            if backend == "g2o":  # the steps native kept (g2o keeps every step it takes)
                n = int(runs[("native_g2o", "cholmod")][0]["accepted"])  # type: ignore[call-overload]
            job = (name, str(g2o_path) if backend == "g2o" else path, backend, variant, n)
            with ctx.Pool(1) as pool:
                runs[(backend, variant)].append(pool.apply(_run, (job,)))
    best = [
        (backend, variant, min(done, key=lambda r: float(r["total"])))  # type: ignore[arg-type]
        for (backend, variant), done in runs.items()
    ]
    return best, notes


def _g2o_input(name: str, path: Path, folder: Path, notes: list[str]) -> Path | None:
    """The file g2o loads (`compare.bench.g2o.g2o_file` when the original will not do), or
    None with a note when g2o cannot run on it."""
    try:
        g2o_module()
    except G2oUnavailable as exc:
        notes.append(str(exc))
        return None
    if Path(name).name in LM_FILES:
        notes.append(f"{name}: no g2o run (Gauss-Newton diverges from its start; LM only)")
        return None
    fmt, ignore = file_spec(name)
    if fmt == "g2o" and has_vertices(path):
        return path
    from native import io

    graph = io.read(path, fmt, ignore_tags=ignore)
    if graph.bearing_range.size:
        notes.append(f"{name}: no g2o run (bearing-range factors have no g2o edge)")
        return None
    written = g2o_file(graph, folder)
    notes.append(f"{name}: g2o reads {written.name}, written once with the start's vertices")
    return written


def render_rows(name: str, rows: list[Row]) -> list[str]:
    """Markdown rows of one file, then the ratios: GTSAM's best and g2o over native."""
    out = []
    by = {(b, v): r for b, v, r in rows}
    for backend, variant, run in rows:
        seconds, iterations = float(str(run["solve"])), int(str(run["iterations"]))
        per_iteration = 1e3 * seconds / max(iterations, 1)
        out.append(
            f"| {name} | {backend} | {variant} | {run['read']:.3f} | {run['solve']:.3f} | "
            f"{per_iteration:.2f} | {run['total']:.3f} | {run['iterations']} | "
            f"{run['cost']:.10g} | {run['peak_mb']:.0f} |"
        )
    native = by[("native", "cholmod")]
    gtsam = min(
        ((b, v, r) for b, v, r in rows if b.startswith("gtsam")),
        key=lambda row: float(row[2]["total"]),  # type: ignore[arg-type]
    )
    ratio = float(gtsam[2]["total"]) / float(native["total"])  # type: ignore[arg-type]
    out.append(
        f"| {name} | GTSAM best ({gtsam[0]} {gtsam[1]}) / native | | | | | {ratio:.2f}x | | | |"
    )
    g2o, ours = by.get(("g2o", SOLVER)), by[("native_g2o", "cholmod")]
    if g2o is not None:
        solve = float(g2o["solve"]) / float(ours["solve"])  # type: ignore[arg-type]
        total = float(g2o["total"]) / float(ours["total"])  # type: ignore[arg-type]
        same = chi2_agrees(float(g2o["cost"]), float(ours["cost"]))  # type: ignore[arg-type]
        verdict = "chi2 equal" if same else "CHI2 DIFFERS"
        if not ours["converged"]:  # far from a minimum the two updates part (g2o.py)
            verdict = f"native GN not converged ({verdict}: the updates differ off the optimum)"
        out.append(
            f"| {name} | g2o / native_g2o | | | {solve:.2f}x | {solve:.2f}x | {total:.2f}x | | "
            f"{verdict} | |"
        )
    return out


HEADER = (
    "| file | backend | config | read s | solve s | ms/it | total s | it | chi2 | peak MB |",
    "|---|---|---|---|---|---|---|---|---|---|",
)
"""``solve s`` is the optimizer from the read graph (g2o: initialization and ``optimize``),
``ms/it`` that over the iterations, ``total s`` reading included; the ratio rows divide the
other side's time by native's (above 1: native is faster). g2o and ``native_g2o`` run the
same iterations, so their per-iteration ratio is their solve ratio."""


def run_files(names: list[str], repeats: int, lm_iterations: int, *, read_speed: bool) -> int:
    """Print the side-by-side table of ``names`` (and the readers' speed); exit code 0."""
    ctx = multiprocessing.get_context("spawn")
    print("\n".join(HEADER), flush=True)
    notes: list[str] = []
    with tempfile.TemporaryDirectory(prefix="slam-xcheck-g2o-") as tmp:
        for name in names:
            rows, file_notes = bench_file(name, repeats, lm_iterations, Path(tmp), ctx)
            print("\n".join(render_rows(name, rows)), flush=True)
            notes += file_notes
    for note in notes:
        print(f"\nnote: {note}")
    if read_speed:
        print("\n| file | lines | ours s | GTSAM loader s | ours lines/s | GTSAM lines/s |")
        print("|---|---|---|---|---|---|")
        for name in names:
            with ctx.Pool(1) as pool:
                ours, theirs, n = pool.apply(_read_speed, (name,))
            print(
                f"| {name} | {n} | {ours:.3f} | {theirs:.3f} | {n / ours:.0f} | {n / theirs:.0f} |"
            )
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m compare.bench.pose_graph``: the table of `FILES` (or ``--files``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1, help="runs per configuration (min kept)")
    parser.add_argument("--files", nargs="*", default=list(FILES), choices=list(FILES))
    parser.add_argument("--victoria-iterations", type=int, default=30)
    parser.add_argument(
        "--whole-process",
        action="store_true",
        help="also time solve, verify and compare as a user runs them (whole_process)",
    )
    args = parser.parse_args(argv)
    code = run_files(args.files, args.repeats, args.victoria_iterations, read_speed=True)
    if args.whole_process:
        from .whole_process import render, run

        course = Path(os.environ.get("SLAM_XCHECK_COURSE_DATA", REPO.parent / "shared/data/course"))
        rows = run(args.files, args.repeats, sorted(course.glob("*.npz")))
        print("\n" + "\n".join(render(rows)), flush=True)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
