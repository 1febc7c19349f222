"""slam_gtsam: configuration, keys, graph construction, initial state, unconstrained
variables and GTSAM error translation."""

from __future__ import annotations

import dataclasses

import gtsam
import numpy as np
import pytest
from helpers import random_linear_dataset, tiny_dataset

from native.schema.dataset import Dataset, DatasetError, load
from slam_gtsam import (
    ConfigError,
    GtsamConfig,
    GtsamError,
    build_graph,
    check_constrained,
    configurations,
    initial_state,
    landmark_key,
    natural_ordering,
    pose_key,
    solve,
    state_from_values,
    values_from_state,
)
from slam_gtsam.errors import gtsam_errors


def _with_unobserved_landmark(dataset: Dataset) -> Dataset:
    """``dataset`` plus one landmark that no observation sees (bypassing load's check)."""
    gt_landmarks = np.vstack([dataset.gt_landmarks, [[50.0, -50.0]]])
    gt_landmarks.setflags(write=False)
    ids = np.arange(gt_landmarks.shape[0], dtype=np.int64)
    return dataclasses.replace(dataset, gt_landmarks=gt_landmarks, landmark_ids=ids)


# --------------------------------------------------------------------------------------
# Config
# --------------------------------------------------------------------------------------


def test_config_defaults_resolve_per_model():
    config = GtsamConfig()
    assert config.resolved("linear").optimizer == "direct"
    assert config.resolved("bearing_range").optimizer == "gn"
    assert config.resolved("bearing_range").label == "gn/colamd/multifrontal_cholesky"
    assert GtsamConfig(optimizer="lm", ordering="metis").label == "lm/metis/multifrontal_cholesky"


def test_config_rejects_direct_for_bearing_range():
    with pytest.raises(ConfigError, match="direct"):
        GtsamConfig(optimizer="direct").resolved("bearing_range")


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("optimizer", "newton"),
        ("ordering", "amd"),
        ("linear_solver", "cholmod"),
        ("prior", "strong"),
        ("max_iterations", 0),
        ("relative_error_tol", -1.0),
        ("heading_sigma", float("nan")),
        ("odometry_heading_sigma", 0.0),
        ("lm_lambda_initial", 0.0),
    ],
)
def test_config_rejects_bad_field(field, value):
    with pytest.raises(ConfigError, match=field):
        GtsamConfig(**{field: value})


def test_configurations_cover_every_combination_once():
    linear = configurations("linear")
    nonlinear = configurations("bearing_range", prior="odom")
    assert len(linear) == 4 * 3 * 4
    assert len(nonlinear) == 3 * 3 * 4
    assert len({c.label for c in linear}) == len(linear)
    assert all(c.optimizer != "direct" for c in nonlinear)
    assert all(c.prior == "odom" for c in nonlinear)
    assert {c.label for c in nonlinear} < {c.label for c in linear}


# --------------------------------------------------------------------------------------
# Keys and values
# --------------------------------------------------------------------------------------


def test_sorted_keys_are_native_column_order():
    rng = np.random.default_rng(11)
    dataset = random_linear_dataset(rng, n_poses=5, n_landmarks=3, n_observations=9)
    assert pose_key(3) == 3
    assert landmark_key(2, dataset.n_poses) == 7
    np.testing.assert_array_equal(landmark_key(np.arange(3), 5), [5, 6, 7])
    ordering = natural_ordering(dataset.layout)
    assert [ordering.at(k) for k in range(ordering.size())] == list(range(8))
    x = rng.normal(size=dataset.n_cols)
    values = values_from_state(dataset, x)
    assert sorted(values.keys()) == list(range(8))
    np.testing.assert_array_equal(values.atPoint2(6), x[dataset.layout.landmark_slice(1)])
    np.testing.assert_array_equal(state_from_values(dataset, values), x)


def test_bearing_range_values_hold_pose2_with_zero_heading():
    rng = np.random.default_rng(12)
    dataset = tiny_dataset("bearing_range", rng)
    x = rng.normal(size=dataset.n_cols)
    values = values_from_state(dataset, x)
    pose = values.atPose2(2)
    assert (pose.x(), pose.y(), pose.theta()) == (x[4], x[5], 0.0)
    np.testing.assert_array_equal(state_from_values(dataset, values), x)


def test_values_from_state_rejects_wrong_size():
    dataset = random_linear_dataset(np.random.default_rng(13))
    with pytest.raises(ValueError, match="n_cols"):
        values_from_state(dataset, np.zeros(dataset.n_cols + 2))


# --------------------------------------------------------------------------------------
# Graph structure
# --------------------------------------------------------------------------------------


def _factor_keys(graph: gtsam.NonlinearFactorGraph) -> list[list[int]]:
    return [list(graph.at(k).keys()) for k in range(graph.size())]


def test_linear_graph_factors_in_measurement_order():
    dataset = random_linear_dataset(np.random.default_rng(14), n_poses=4, n_landmarks=3)
    fg = build_graph(dataset)
    graph = fg.graph
    assert fg.n_measurement_factors == 1 + dataset.n_odometry + dataset.n_observations
    assert fg.n_heading_factors == 0
    assert isinstance(graph.at(0), gtsam.PriorFactorPoint2)
    assert all(isinstance(graph.at(k), gtsam.BetweenFactorPoint2) for k in range(1, graph.size()))
    expected = (
        [[0]]
        + [[t, t + 1] for t in range(dataset.n_odometry)]
        + [
            [int(i), dataset.n_poses + int(j)]
            for i, j in zip(dataset.pose_idx, dataset.landmark_idx, strict=True)
        ]
    )
    assert _factor_keys(graph) == expected
    np.testing.assert_array_equal(graph.at(1).measured(), dataset.odom[0])
    np.testing.assert_array_equal(
        graph.at(1 + dataset.n_odometry).measured(), dataset.measurements[0]
    )


def test_graph_noise_models_are_shared_full_covariances():
    dataset = random_linear_dataset(np.random.default_rng(15))
    graph = build_graph(dataset, prior="odom").graph
    odometry = graph.at(1).noiseModel()
    landmark = graph.at(graph.size() - 1).noiseModel()
    assert isinstance(odometry, gtsam.noiseModel.Gaussian)
    np.testing.assert_allclose(odometry.covariance(), dataset.sigma_odom, rtol=1e-12)
    np.testing.assert_allclose(landmark.covariance(), dataset.sigma_landmark, rtol=1e-12)
    np.testing.assert_allclose(
        graph.at(0).noiseModel().covariance(), dataset.sigma_odom, rtol=1e-12
    )
    np.testing.assert_allclose(
        build_graph(dataset).graph.at(0).noiseModel().covariance(), np.eye(2)
    )


def test_bearing_range_graph_structure():
    dataset = tiny_dataset("bearing_range", np.random.default_rng(16))
    fg = build_graph(dataset, heading_sigma=1e-5, odometry_heading_sigma=2e-5)
    graph = fg.graph
    n_meas = fg.n_measurement_factors
    assert graph.size() == n_meas + dataset.n_poses
    assert isinstance(graph.at(0), gtsam.PoseTranslationPrior2D)
    assert isinstance(graph.at(1), gtsam.BetweenFactorPose2)
    assert isinstance(graph.at(1 + dataset.n_odometry), gtsam.BearingRangeFactor2D)
    assert all(
        isinstance(graph.at(k), gtsam.PoseRotationPrior2D) for k in range(n_meas, graph.size())
    )
    odometry = graph.at(1)
    assert odometry.measured().theta() == 0.0
    np.testing.assert_allclose(
        [odometry.measured().x(), odometry.measured().y()], dataset.odom[0], rtol=0, atol=0
    )
    cov = odometry.noiseModel().covariance()
    np.testing.assert_allclose(cov[:2, :2], dataset.sigma_odom, rtol=1e-12)
    np.testing.assert_allclose(cov[2], [0.0, 0.0, 4e-10], rtol=1e-12, atol=1e-25)
    observation = graph.at(1 + dataset.n_odometry).measured()
    bearing, rng_ = dataset.measurements[0]
    np.testing.assert_allclose(observation.range(), rng_, rtol=1e-15)
    np.testing.assert_allclose(
        observation.bearing().theta(), np.angle(np.exp(1j * bearing)), rtol=0, atol=1e-15
    )
    np.testing.assert_allclose(graph.at(n_meas).noiseModel().sigmas(), [1e-5], rtol=1e-12)


# --------------------------------------------------------------------------------------
# Initial state
# --------------------------------------------------------------------------------------


def test_initial_state_chains_odometry_and_uses_first_observation():
    dataset = random_linear_dataset(np.random.default_rng(17), n_poses=5, n_landmarks=3)
    trajectory, landmarks = dataset.layout.split(initial_state(dataset))
    np.testing.assert_allclose(trajectory[0], [0.0, 0.0], atol=0)
    np.testing.assert_allclose(trajectory[3], dataset.odom[:3].sum(axis=0), rtol=1e-14)
    for j in range(dataset.n_landmarks):
        first = int(np.flatnonzero(dataset.landmark_idx == j)[0])
        expected = trajectory[dataset.pose_idx[first]] + dataset.measurements[first]
        np.testing.assert_allclose(landmarks[j], expected, rtol=1e-14)


def test_initial_state_bearing_range_polar_offset():
    dataset = tiny_dataset("bearing_range", np.random.default_rng(18))
    trajectory, landmarks = dataset.layout.split(initial_state(dataset))
    first = int(np.flatnonzero(dataset.landmark_idx == 1)[0])
    bearing, rng_ = dataset.measurements[first]
    expected = trajectory[dataset.pose_idx[first]] + rng_ * np.array(
        [np.cos(bearing), np.sin(bearing)]
    )
    np.testing.assert_allclose(landmarks[1], expected, rtol=1e-14)


# --------------------------------------------------------------------------------------
# Unconstrained variables and GTSAM errors
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["linear", "bearing_range"])
def test_unobserved_landmark_is_reported_before_solving(model):
    dataset = _with_unobserved_landmark(tiny_dataset(model, np.random.default_rng(19)))
    missing = dataset.n_landmarks - 1
    with pytest.raises(DatasetError, match=f"landmark {missing} has no factor") as info:
        solve(dataset)
    assert "\n" not in str(info.value)
    with pytest.raises(DatasetError, match=f"landmark {missing}"):
        check_constrained(dataset)


def test_graph_with_missing_factor_is_reported():
    dataset = random_linear_dataset(
        np.random.default_rng(20), n_poses=4, n_landmarks=2, n_observations=2
    )
    graph = build_graph(dataset).graph
    check_constrained(dataset, graph)
    last = graph.size() - 1
    lonely = int(dataset.landmark_idx[-1])
    graph.remove(last)
    with pytest.raises(DatasetError, match=f"landmark {lonely} has no factor"):
        check_constrained(dataset, graph)


def test_indeterminant_system_becomes_one_line_naming_the_variable():
    # Without the heading holds a Pose2's heading is free on a one-pose graph: GTSAM
    # throws an indeterminant-system exception mentioning the pose's key.
    dataset = tiny_dataset("bearing_range", np.random.default_rng(21))
    fg = build_graph(dataset)
    graph = gtsam.NonlinearFactorGraph()
    for k in range(fg.n_measurement_factors):
        graph.add(fg.graph.at(k))
    values = values_from_state(dataset, initial_state(dataset))
    with (
        pytest.raises(
            GtsamError, match=r"indeterminant linear system near (pose|landmark) \d+"
        ) as info,
        gtsam_errors(dataset, "Gauss-Newton"),
    ):
        gtsam.GaussNewtonOptimizer(graph, values, gtsam.GaussNewtonParams()).optimize()
    assert "\n" not in str(info.value)


def test_course_files_have_every_variable_constrained(course_file):
    dataset = load(course_file)
    check_constrained(dataset, build_graph(dataset).graph)


def test_degenerate_start_is_reported_through_solve():
    # Every landmark on top of its robot: bearing and its Jacobian are undefined there,
    # GTSAM finds the system indeterminant and solve() says where in one line.
    dataset = tiny_dataset("bearing_range", np.random.default_rng(22))
    with pytest.raises(
        GtsamError, match=r"Gauss-Newton: indeterminant .* near landmark \d+"
    ) as info:
        solve(dataset, initial=np.zeros(dataset.n_cols))
    assert "\n" not in str(info.value)
