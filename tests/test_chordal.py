"""Chordal initialization: exact on noise-free graphs, and a start from which Gauss-Newton
reaches the same optimum as from GTSAM's LAGO (gtsam.lago.initialize)."""

from __future__ import annotations

import dataclasses

import gtsam
import numpy as np
import pytest
from pose_graph_helpers import random_pose_graph
from public_data import data_path

from native import io
from native.pose_graph import se2
from native.pose_graph.chordal import chordal_initialization
from native.pose_graph.solver import solve_pose_graph
from native.schema.pose_graph import FactorTable


def test_noise_free_graph_is_recovered_exactly() -> None:
    graph, truth, landmarks = random_pose_graph(np.random.default_rng(31), noise=0.0)
    graph = dataclasses.replace(graph, poses=truth)  # pose 0 anchors at the truth
    poses, lms = chordal_initialization(graph)
    np.testing.assert_allclose(poses[:, :2], truth[:, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(se2.wrap_angle(poses[:, 2] - truth[:, 2]), 0, atol=1e-10)
    np.testing.assert_allclose(lms, landmarks, rtol=0, atol=1e-9)


def test_chordal_start_reaches_the_optimum() -> None:
    graph, _truth, _ = random_pose_graph(np.random.default_rng(32), noise=0.05)
    reference = solve_pose_graph(graph)
    result = solve_pose_graph(graph, initial=chordal_initialization(graph))
    assert result.converged
    np.testing.assert_allclose(result.cost, reference.cost, rtol=1e-10)


def _lago(graph) -> np.ndarray:
    """gtsam.lago.initialize on the relative poses (LAGO needs diagonal noise: diag(Omega))."""
    fg = gtsam.NonlinearFactorGraph()
    rp = graph.relative_pose
    for i, j, z, omega in zip(rp.i, rp.j, rp.z, rp.information, strict=True):
        noise = gtsam.noiseModel.Diagonal.Precisions(np.diag(omega))
        fg.add(gtsam.BetweenFactorPose2(int(i), int(j), gtsam.Pose2(*z), noise))
    fg.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    values = gtsam.lago.initialize(fg)
    p = [values.atPose2(i) for i in range(graph.n_poses)]
    return np.array([[q.x(), q.y(), q.theta()] for q in p])


@pytest.mark.parametrize("name", ["intel-freiburg.g2o", "manhattan-sesync.g2o"])
def test_chordal_and_lago_starts_reach_one_optimum(name: str) -> None:
    graph = io.read(data_path(name))
    graph = dataclasses.replace(graph, landmark_xy=FactorTable.empty(2))
    chordal = chordal_initialization(graph, pose0=np.zeros(3))
    lago = _lago(graph)
    a = solve_pose_graph(graph, initial=chordal)
    b = solve_pose_graph(graph, initial=(lago, np.zeros((0, 2))))
    heading = np.abs(se2.wrap_angle(chordal[0][:, 2] - lago[:, 2])).max()
    print(
        f"{name}: chordal vs LAGO start max |dtheta| {heading:.3g} rad; GN chi2 from chordal "
        f"{a.cost:.10g} ({a.iterations} it), from LAGO {b.cost:.10g} ({b.iterations} it)"
    )
    assert a.converged
    assert b.converged
    np.testing.assert_allclose(a.cost, b.cost, rtol=1e-10)
    assert heading < 0.5, "two global initializations of one graph, not unrelated guesses"
