"""ATE / RPE against constructed errors, TUM round trip, and the manhattan ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from public_data import data_path

from native import io
from native.pose_graph import se2
from native.pose_graph.initialization import chain_poses
from native.pose_graph.solver import solve_pose_graph
from native.pose_graph.trajectory_metrics import align_se2, ate, read_tum, rpe, write_tum


def _trajectory(rng: np.random.Generator, n: int = 50) -> np.ndarray:
    steps = np.column_stack(
        [rng.uniform(0.5, 1.0, n - 1), rng.normal(0, 0.1, n - 1), rng.normal(0, 0.2, n - 1)]
    )
    poses = np.zeros((n, 3))
    for k in range(1, n):
        poses[k] = se2.compose(poses[k - 1], steps[k - 1])
    return poses


def test_rigid_motion_has_zero_ate_and_rpe() -> None:
    truth = _trajectory(np.random.default_rng(41))
    T = np.array([3.0, -2.0, 1.2])
    moved = se2.compose(np.broadcast_to(T, truth.shape), truth)
    np.testing.assert_allclose(align_se2(moved, truth), se2.inverse(T), atol=1e-12)
    assert ate(moved, truth).max < 1e-12
    trans, rot = rpe(moved, truth)
    assert trans.max < 1e-12
    assert rot.max < 1e-12


def test_known_offsets_give_known_errors() -> None:
    truth = _trajectory(np.random.default_rng(42))
    est = truth.copy()
    est[::2, 0] += 0.1  # +-0.05 m about the best alignment, in x
    est[1::2, 0] -= 0.1
    stats = ate(est, truth)
    np.testing.assert_allclose(stats.rmse, 0.1, rtol=1e-2)
    trans, _ = rpe(est, truth)
    assert trans.max > 0.19


def test_tum_round_trip(tmp_path: Path) -> None:
    poses = _trajectory(np.random.default_rng(43), 10)
    stamps, back = read_tum(write_tum(tmp_path / "t.tum", poses))
    np.testing.assert_array_equal(stamps, np.arange(10.0))
    np.testing.assert_allclose(back[:, :2], poses[:, :2], rtol=0, atol=0)
    np.testing.assert_allclose(se2.wrap_angle(back[:, 2] - poses[:, 2]), 0, atol=1e-15)


@pytest.mark.parametrize("delta", [1, 10])
def test_manhattan_against_its_ground_truth(delta: int) -> None:
    graph = io.read(data_path("manhattanOlson3500.txt"), "isam")
    truth = chain_poses(io.read(data_path("manhattanOlson3500_groundtruth.txt"), "isam"))
    est = solve_pose_graph(graph)
    start = chain_poses(graph)
    a_est, a_start = ate(est.poses, truth), ate(start, truth)
    trans, rot = rpe(est.poses, truth, delta)
    print(
        f"manhattanOlson3500: ATE rmse {a_est.rmse:.4g} m (odometry {a_start.rmse:.4g} m); "
        f"RPE({delta}) rmse {trans.rmse:.4g} m, {rot.rmse:.4g} rad"
    )
    # measured: 0.794 m against 4.09 m from chained odometry
    assert a_est.rmse < 0.25 * a_start.rmse, "optimizing the graph removes most of the drift"
