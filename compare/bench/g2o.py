"""Real g2o (PyPI ``g2opy``) on a pose-graph file, for the bench's third column.

g2o's own loader (``SparseOptimizer.load``), Gauss-Newton with the Eigen sparse Cholesky of
the SE(2) block solver (``BlockSolverSE2`` + ``LinearSolverEigenSE2``, or the variable-size
``BlockSolverX`` when the file has ``VERTEX_XY`` landmarks; the wheel has no CHOLMOD), the
first pose vertex fixed (g2o's gauge), ``optimize(iterations)`` from the file's
vertices. Its residual is g2o's ``EdgeSE2``: ``toVector(z^{-1} (p_i^{-1} p_j))``, native's
``--convention g2o``; with the same start, gauge and iterations both reach the same chi2.
The two updates agree to first order only: g2o's ``VertexSE2::oplusImpl`` adds ``(dx, dy)``
to the translation in the world frame and ``dtheta`` to the heading, native retracts by
``p * Expmap(d)``. Gauss-Newton's step is the same either way (the parametrizations differ
by a rotation of the step), so converging runs reach the same fixed point; a diverging run
(w10000 in g2o's convention from its start) takes different steps and is not compared.

g2o loads only ``VERTEX_SE2``/``EDGE_SE2`` text with vertices: `g2o_file` writes any other
pose graph (no vertices, like SE-Sync's manhattan; another format, like w10000's) once as
g2o with the start native uses (`native.pose_graph.initialization.initial_values`).

Reference: Kümmerle et al., *g2o: A General Framework for Graph Optimization* (ICRA 2011);
g2o ``EdgeSE2::computeError``, ``SparseOptimizer::optimize``.
"""

from __future__ import annotations

import dataclasses
import resource
import time
from pathlib import Path
from typing import Any

CHI2_RTOL = 1e-7
"""Relative difference allowed between g2o's final chi2 and native's in g2o's convention.
Both run Gauss-Newton to the same fixed point from the same start; the last step changes the
cost by ~1e-12 relatively, and the two Cholesky factorizations (Eigen's simplicial LDLᵀ,
CHOLMOD's) differ in rounding only, so on the public files they agree to ~1e-11 (measured:
intel-freiburg 359.99611160115 both); 1e-7 flags a different problem (another convention,
gauge or start changes chi2 by 1e-4 or more) without failing on rounding."""

SOLVER = "eigen"
"""The linear solver g2o runs (the wheel's sparse Cholesky; CHOLMOD is not built in)."""


class G2oUnavailable(RuntimeError):
    """g2opy is not installed (``pip install 'slam-xcheck[g2o]'``)."""


def g2o_module() -> Any:
    """The ``g2opy`` module; `G2oUnavailable` with the install hint if it is missing."""
    try:
        import g2opy
    except ImportError as exc:
        raise G2oUnavailable(f"g2o not measured: {exc} (pip install g2opy)") from None
    return g2opy


def has_vertices(path: Path) -> bool:
    """Whether a ``.g2o`` file holds ``VERTEX_SE2`` lines (g2o's loader needs them)."""
    with path.open() as handle:
        return any(line.startswith("VERTEX_SE2") for line in handle)


def g2o_file(graph: Any, folder: Path) -> Path:
    """``graph`` (a `native.schema.pose_graph.PoseGraph`) as a g2o file in ``folder``, its
    vertices the start native uses; written once, the path returned on later calls.

    Raises
    ------
    ValueError
        The graph has bearing-range factors (g2o's text format has no such edge).
    """
    from native import io
    from native.pose_graph.initialization import initial_values

    path = folder / f"{graph.name}.start.g2o"
    if path.is_file():
        return path
    poses, landmarks = initial_values(graph)
    start = dataclasses.replace(
        graph, poses=poses, landmarks=landmarks if graph.n_landmarks else graph.landmarks
    )
    io.write(start, path, "g2o")
    return path


def run_g2o(path: str | Path, iterations: int) -> dict[str, object]:
    """One g2o run in this process: load, fix the first pose vertex, ``iterations`` Gauss-Newton
    steps. Seconds of ``read`` (load), ``solve`` (initialization + optimize), ``optimize``
    alone and ``total``; the chi2 at the start and the end; peak RSS [MB]."""
    g2o = g2o_module()
    with Path(path).open() as handle:
        lines = [line for line in handle if line.startswith("VERTEX_")]
    landmarks = any(line.startswith("VERTEX_XY") for line in lines)  # 2 unknowns each
    first_pose = min(int(line.split()[1]) for line in lines if line.startswith("VERTEX_SE2"))
    t0 = time.perf_counter()
    optimizer = g2o.SparseOptimizer()
    if landmarks:
        block_solver = g2o.BlockSolverX(g2o.LinearSolverEigenX())
    else:
        block_solver = g2o.BlockSolverSE2(g2o.LinearSolverEigenSE2())
    optimizer.set_algorithm(g2o.OptimizationAlgorithmGaussNewton(block_solver))
    if not optimizer.load(str(path)):
        raise ValueError(f"{path}: g2o could not load the file")
    t_read = time.perf_counter() - t0
    optimizer.vertices()[first_pose].set_fixed(True)  # native's pose 0 (ids are shared)
    optimizer.initialize_optimization()
    optimizer.compute_active_errors()
    initial = optimizer.chi2()
    t1 = time.perf_counter()
    done = optimizer.optimize(iterations)
    t2 = time.perf_counter()
    return {
        "read": t_read,
        "solve": t2 - t0 - t_read,
        "optimize": t2 - t1,
        "total": t2 - t0,
        "iterations": int(done),
        "initial_cost": float(initial),
        "cost": float(optimizer.chi2()),
        "converged": True,
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def chi2_agrees(g2o_cost: float, native_cost: float) -> bool:
    """Whether g2o's chi2 equals native's g2o-convention chi2 within `CHI2_RTOL`."""
    return abs(g2o_cost - native_cost) <= CHI2_RTOL * abs(native_cost)
