"""The bearing-range measurement model: values, analytic Jacobian, angle wrapping, zero range."""

from __future__ import annotations

import math

import numpy as np
import pytest

from native.course.bearing_range import (
    MIN_RANGE,
    ZeroRangeError,
    bearing_range,
    bearing_range_D_pose_landmark,
    bearing_range_residual,
    wrap_angle,
)

FD_RELATIVE_STEP = 1e-5
"""Central-difference step as a fraction of each pair's range: truncation error ~1e-10
relative, far above rounding for coordinates of ~10 m (1e-15 m / 1e-5 range)."""

FD_RTOL = 1e-6
"""Jacobian vs central differences, relative to the largest entry of the block: the
rounding of ``l - r`` (~1e-15 m at 10 m coordinates) over a step of 1e-5 of a 1 mm range
leaves ~1e-7 relative error in the difference quotient."""

EXACT = 1e-15
"""Values that are exact up to one or two roundings of O(1) quantities."""


def _central_difference(robot: np.ndarray, landmark: np.ndarray) -> np.ndarray:
    """``(n, 2, 4)`` central differences of `bearing_range` w.r.t. (rx, ry, lx, ly).

    Bearing differences are wrapped: the bearing jumps by 2 pi across the -x axis.
    """
    points = np.hstack([robot, landmark])  # (n, 4)
    rho = np.linalg.norm(landmark - robot, axis=1)
    step = FD_RELATIVE_STEP * rho  # (n,)
    jac = np.empty((len(points), 2, 4))
    for k in range(4):
        e = np.zeros_like(points)
        e[:, k] = step
        plus = bearing_range((points + e)[:, :2], (points + e)[:, 2:])
        minus = bearing_range((points - e)[:, :2], (points - e)[:, 2:])
        diff = plus - minus
        diff[:, 0] = wrap_angle(diff[:, 0])
        jac[:, :, k] = diff / (2.0 * step[:, None])
    return jac


def _pairs(rng: np.random.Generator, n: int, ranges: np.ndarray, bearings: np.ndarray):
    robot = rng.uniform(-10.0, 10.0, size=(n, 2))
    landmark = robot + ranges[:, None] * np.column_stack([np.cos(bearings), np.sin(bearings)])
    return robot, landmark


@pytest.mark.parametrize(
    ("seed", "bearing_low", "bearing_high", "range_low", "range_high"),
    [
        pytest.param(0, -np.pi, np.pi, 0.5, 20.0, id="random"),
        pytest.param(1, np.pi - 1e-6, np.pi, 0.5, 20.0, id="near_plus_pi"),
        pytest.param(2, -np.pi, -np.pi + 1e-6, 0.5, 20.0, id="near_minus_pi"),
        pytest.param(3, -np.pi, np.pi, 1e-3, 1e-2, id="short_range"),
        pytest.param(4, np.pi - 1e-4, np.pi + 1e-4, 1e-3, 1e-2, id="short_range_near_pi"),
    ],
)
def test_jacobian_matches_central_differences(
    seed: int, bearing_low: float, bearing_high: float, range_low: float, range_high: float
) -> None:
    rng = np.random.default_rng(seed)
    n = 200
    robot, landmark = _pairs(
        rng, n, rng.uniform(range_low, range_high, n), rng.uniform(bearing_low, bearing_high, n)
    )
    analytic = bearing_range_D_pose_landmark(robot, landmark)
    numeric = _central_difference(robot, landmark)
    assert analytic.shape == (n, 2, 4)
    for row in range(2):
        scale = np.abs(analytic[:, row, :]).max(axis=1, keepdims=True)  # (n, 1)
        np.testing.assert_allclose(
            analytic[:, row, :] / scale, numeric[:, row, :] / scale, rtol=0, atol=FD_RTOL
        )


def test_jacobian_pose_block_is_minus_landmark_block() -> None:
    """h depends on l - r only."""
    rng = np.random.default_rng(1)
    robot, landmark = _pairs(rng, 50, rng.uniform(0.1, 5, 50), rng.uniform(-4, 4, 50))
    jac = bearing_range_D_pose_landmark(robot, landmark)
    np.testing.assert_array_equal(jac[:, :, :2], -jac[:, :, 2:])


def test_known_values() -> None:
    robot = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, -1.0], [0.0, 0.0]])
    landmark = np.array([[0.0, 2.0], [-2.0, 1.0], [5.0, 3.0], [-1.0, -0.0]])
    expected = np.array(
        [[np.pi / 2, 2.0], [np.pi, 3.0], [math.atan2(4.0, 3.0), 5.0], [-np.pi, 1.0]]
    )
    np.testing.assert_allclose(bearing_range(robot, landmark), expected, rtol=EXACT, atol=EXACT)


def test_wrap_angle_range_idempotent_periodic() -> None:
    rng = np.random.default_rng(7)
    special = np.array(
        [0.0, np.pi, -np.pi, 3 * np.pi, -3 * np.pi, np.nextafter(np.pi, 0), 2 * np.pi, 1e6]
    )
    angles = np.concatenate([rng.uniform(-50.0, 50.0, 10_000), special])
    wrapped = wrap_angle(angles)
    assert wrapped.shape == angles.shape
    assert np.all(wrapped >= -np.pi), wrapped.min()
    assert np.all(wrapped < np.pi), wrapped.max()
    np.testing.assert_array_equal(wrap_angle(wrapped), wrapped)  # idempotent
    # Same angle: the difference to the input is a multiple of 2 pi.
    turns = (angles - wrapped) / (2 * np.pi)
    np.testing.assert_allclose(turns, np.rint(turns), rtol=0, atol=1e-9)
    # 2 pi periodic (away from the branch cut, where rounding may pick either end).
    inner = wrapped[np.abs(np.abs(wrapped) - np.pi) > 1e-9]
    for k in (-3, -1, 1, 2, 5):
        np.testing.assert_allclose(wrap_angle(inner + 2 * np.pi * k), inner, rtol=0, atol=1e-12)
    assert wrap_angle(np.pi) == -np.pi
    assert wrap_angle(-np.pi) == -np.pi


def test_residual_wraps_bearing_only() -> None:
    measured = np.array([[-np.pi - 0.1, 4.0], [np.pi - 0.05, 2.0], [0.3, 1.0]])
    predicted = np.array([[np.pi - 0.05, 3.5], [-np.pi + 0.05, 2.5], [0.1, 1.0]])
    # (-pi - 0.1) - (pi - 0.05) = -2 pi - 0.05 -> -0.05;  (pi - 0.05) - (-pi + 0.05) -> -0.1
    expected = np.array([[-0.05, 0.5], [-0.1, -0.5], [0.2, 0.0]])
    np.testing.assert_allclose(
        bearing_range_residual(measured, predicted), expected, rtol=0, atol=1e-12
    )


def test_zero_range_is_a_clear_error_not_nan() -> None:
    robot = np.array([[0.0, 0.0], [1.0, 2.0], [3.0, 3.0]])
    landmark = np.array([[1.0, 0.0], [1.0, 2.0], [3.0, 3.0 + MIN_RANGE / 2]])
    for function in (bearing_range, bearing_range_D_pose_landmark):
        with pytest.raises(ZeroRangeError, match=r"observation 1 \(of 3\)") as info:
            function(robot, landmark)
        assert isinstance(info.value, ValueError)
        assert info.value.row == 1
        assert info.value.distance == 0.0


def test_inputs_are_not_modified() -> None:
    rng = np.random.default_rng(3)
    robot, landmark = _pairs(rng, 10, rng.uniform(1, 2, 10), rng.uniform(-3, 3, 10))
    robot_copy, landmark_copy = robot.copy(), landmark.copy()
    bearing_range(robot, landmark)
    bearing_range_D_pose_landmark(robot, landmark)
    np.testing.assert_array_equal(robot, robot_copy)
    np.testing.assert_array_equal(landmark, landmark_copy)
