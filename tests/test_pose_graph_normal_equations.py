"""The normal equations assembled on a fixed structure equal ``A^T A``, ``A^T b`` and
``||b||^2`` of the whitened Jacobian, and steps from them equal the steps from ``A``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse

from native.pose_graph import se2
from native.pose_graph.linearization import linearize, whiten
from native.pose_graph.normal_equations import (
    NormalEquationsSolver,
    normal_equations,
    normal_equations_structure,
)
from native.pose_graph.solver import PoseGraphSolverConfig, solve_pose_graph
from native.schema.pose_graph import FactorTable
from native.solvers.registry import available_methods, solver_spec
from tests.pose_graph_helpers import random_pose_graph

NORMAL_METHODS = [m for m in available_methods() if solver_spec(m).factorizes == "AtA"]


def _graph(gauge: str, *, self_loop: bool = False):
    graph = random_pose_graph(np.random.default_rng(21), gauge=gauge)[0]
    if self_loop:  # a factor from a pose to itself (the readers refuse it; code may build it)
        rp = graph.relative_pose
        extra = FactorTable(
            np.append(rp.i, 3),
            np.append(rp.j, 3),
            np.vstack([rp.z, [0.01, -0.02, 0.03]]),
            np.concatenate([rp.information, rp.information[:1]]),
        )
        graph = dataclasses.replace(graph, relative_pose=extra)
    return graph


@pytest.mark.parametrize("self_loop", [False, True], ids=["plain", "self_loop"])
@pytest.mark.parametrize("gauge", ["prior", "fixed"])
def test_normal_equations_equal_the_products_of_A(gauge: str, self_loop: bool) -> None:
    graph = _graph(gauge, self_loop=self_loop)
    wg = whiten(graph, graph.poses)
    poses = se2.retract(graph.poses, 0.1 * np.random.default_rng(3).normal(size=graph.poses.shape))
    A, b = linearize(wg, poses, graph.landmarks)
    structure = normal_equations_structure(wg)
    system = normal_equations(wg, structure, poses, graph.landmarks)
    AtA = (A.T @ A).toarray()
    lower = structure.lower(system.data)
    assert lower.shape == (wg.n_cols, wg.n_cols)
    assert scipy.sparse.triu(lower, k=1).nnz == 0, "only the lower triangle is stored"
    scale = np.abs(AtA).max()
    np.testing.assert_allclose(np.tril(lower.toarray()), np.tril(AtA), rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(structure.full(system.data).toarray(), AtA, atol=1e-12 * scale)
    np.testing.assert_allclose(system.Atb, A.T @ b, rtol=0, atol=1e-12 * np.abs(A.T @ b).max())
    np.testing.assert_allclose(system.cost, b @ b, rtol=1e-13)
    diagonal = structure.lower(np.arange(structure.nnz, dtype=float)).diagonal()
    np.testing.assert_array_equal(structure.diagonal, diagonal.astype(np.int64))


@pytest.mark.parametrize("damping", [0.0, 1e-3])
@pytest.mark.parametrize("method", NORMAL_METHODS)
def test_steps_equal_the_least_squares_steps(method: str, damping: float) -> None:
    graph = _graph("fixed")  # the 1e-6 prior makes A^T A too ill-conditioned for pinv's cut
    wg = whiten(graph, graph.poses)
    A, b = linearize(wg, graph.poses, graph.landmarks)
    structure = normal_equations_structure(wg)
    system = normal_equations(wg, structure, graph.poses, graph.landmarks)
    solver = NormalEquationsSolver(structure, method)
    n = A.shape[1]
    stacked = scipy.sparse.vstack([A, np.sqrt(damping) * scipy.sparse.eye(n)]).toarray()
    expected = np.linalg.lstsq(stacked, np.concatenate([b, np.zeros(n)]), rcond=None)[0]
    for _ in range(2):  # the second solve reuses the analysis and refactorizes in place
        x = solver.solve(system, damping)
        np.testing.assert_allclose(x, expected, rtol=0, atol=1e-8 * np.abs(expected).max())


def test_a_method_that_factorizes_A_is_refused() -> None:
    graph = _graph("prior")
    structure = normal_equations_structure(whiten(graph, graph.poses))
    with pytest.raises(ValueError, match="factorizes A"):
        NormalEquationsSolver(structure, "qr_colamd")


@pytest.mark.parametrize("optimizer", ["gn", "lm"])
def test_the_normal_equation_path_reaches_the_same_optimum_as_qr(optimizer: str) -> None:
    graph = _graph("fixed")
    ne = solve_pose_graph(graph, PoseGraphSolverConfig(optimizer=optimizer, method="cholmod"))
    qr = solve_pose_graph(graph, PoseGraphSolverConfig(optimizer=optimizer, method="qr_colamd"))
    print(f"cholmod chi2 {ne.cost:.15g}, qr_colamd {qr.cost:.15g}")
    assert ne.converged, ne.notes
    assert qr.converged, qr.notes
    np.testing.assert_allclose(ne.cost, qr.cost, rtol=1e-12)
    np.testing.assert_allclose(ne.poses[:, :2], qr.poses[:, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ne.landmarks, qr.landmarks, rtol=0, atol=1e-9)
