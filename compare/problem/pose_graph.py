"""A planar pose graph as a `Problem`: SE(2) poses and landmarks; the gauge prior (or a fixed
pose 0), relative-pose, landmark-in-frame and bearing-range factors.

The exact cost is GTSAM's convention (``BetweenFactorPose2``'s ``Log(z⁻¹ p_i⁻¹ p_j)``) with
the exact ``Logmap`` derivative: the cost both backends are asked to minimize. GTSAM 4.3's
own Jacobian approximates that derivative for small rotation errors; estimates are judged
in the exact one, so GTSAM's approximation shows as its estimate's distance from optimality,
never as a tolerance (`compare.checks.optimality`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse

from native.pose_graph.factors import Convention
from native.pose_graph.linearization import WhitenedGraph, linearize, whiten
from native.schema.pose_graph import PoseGraph

from .model import Estimate, FactorBlock, FactorKind, Problem, VariableBlock


def pose_graph_problem(
    graph: PoseGraph, anchor: np.ndarray, convention: Convention = "gtsam"
) -> Problem:
    """``graph`` as a `Problem` whose gauge prior holds pose 0 at ``anchor[0]``.

    Parameters
    ----------
    graph : native.schema.pose_graph.PoseGraph
    anchor : ndarray, shape (n_poses, 3)
        Poses whose first one the gauge prior holds (the common start of a comparison).
    convention : {'gtsam', 'g2o'}
        Residual of the relative-pose factors: the cost being judged (``gtsam``: what both
        backends of `compare` minimize).
    """
    wg = whiten(graph, np.asarray(anchor, dtype=float), convention, "exact")
    row = 0
    factors: list[FactorBlock] = []
    if graph.gauge == "prior" and graph.n_poses:
        factors.append(FactorBlock("prior", 1, 0, 3))
        row = 3
    kinds: tuple[tuple[FactorKind, int, int], ...] = (
        ("relative_pose", graph.relative_pose.size, 3),
        ("landmark_in_frame", graph.landmark_xy.size, 2),
        ("bearing_range", graph.bearing_range.size, 2),
    )
    for kind, count, rows in kinds:
        if count:
            factors.append(FactorBlock(kind, count, row, rows))
        row += count * rows
    fixed = 1 if graph.gauge == "fixed" and graph.n_poses else 0
    n_pose_cols = 3 * (graph.n_poses - fixed)

    def lin(estimate: Estimate) -> tuple[scipy.sparse.csr_array, np.ndarray]:
        return linearize(wg, estimate.poses, estimate.landmarks)

    return Problem(
        name=graph.name,
        variables=(
            VariableBlock("pose", graph.n_poses, 0, fixed),
            VariableBlock("landmark", graph.n_landmarks, n_pose_cols),
        ),
        factors=tuple(factors),
        n_rows=graph.n_rows,
        n_cols=wg.n_cols,
        linearize=lin,
        convention=f"{convention} relative-pose residual, exact Logmap derivative",
        measured=_measured(wg),
    )


def _measured(wg: WhitenedGraph) -> np.ndarray:
    """``|R_k| |z_k|`` per row, in `native.pose_graph.linearization`'s row order: the gauge
    prior's pose, then each table's measurements (`compare.problem.Problem.measured`)."""
    parts = []
    graph = wg.graph
    if graph.gauge == "prior" and graph.n_poses:
        assert wg.prior_pose is not None
        parts.append(np.abs(wg.prior_pose) / graph.prior_sigma)
    for table, R in zip(wg.tables, wg.sqrt_informations, strict=True):
        if table.size:
            parts.append(np.einsum("kij,kj->ki", np.abs(R), np.abs(table.z)).ravel())
    out = np.concatenate(parts) if parts else np.zeros(0)
    assert out.shape == (graph.n_rows,), out.shape
    return out
