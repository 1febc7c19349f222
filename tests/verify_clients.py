"""The real clients the verify tests run (evo, g2opy, gtsam): skipped when absent on a
developer's machine, a failure in CI (``CI=true``), where the test extra installs them."""

from __future__ import annotations

import importlib
import os
from pathlib import Path
from types import ModuleType

import pytest


def client(module: str) -> ModuleType:
    """``import module``; skip when it is missing, unless ``CI=true`` (then the ImportError)."""
    if os.environ.get("CI") == "true":
        return importlib.import_module(module)
    return pytest.importorskip(module)


def g2o_optimize(src: Path, dst: Path, iterations: int) -> list[float]:
    """Real g2o's own Gauss-Newton on ``src`` (g2opy: load, the first pose fixed, the
    variable-size block solver with Eigen's sparse Cholesky), saved to ``dst``; chi2 after
    ``iterations``, and after one more."""
    g2o = client("g2opy")
    optimizer = g2o.SparseOptimizer()
    solver = g2o.BlockSolverX(g2o.LinearSolverEigenX())
    optimizer.set_algorithm(g2o.OptimizationAlgorithmGaussNewton(solver))
    assert optimizer.load(str(src))
    poses = sorted(i for i, v in optimizer.vertices().items() if isinstance(v, g2o.VertexSE2))
    optimizer.vertex(poses[0]).set_fixed(True)
    assert optimizer.initialize_optimization()
    assert optimizer.optimize(iterations) == iterations
    assert optimizer.save(str(dst))
    optimizer.compute_active_errors()  # chi2() is the value before the last update otherwise
    before = optimizer.chi2()
    optimizer.optimize(1)
    optimizer.compute_active_errors()
    return [before, optimizer.chi2()]
