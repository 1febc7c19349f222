"""A `Dataset` as a GTSAM `NonlinearFactorGraph` of GTSAM's own C++ factors.

Factor order is the course's measurement (row) order, then the heading holds::

    factor 0                          prior on pose 0 at the origin
    factors 1 .. n_odom               odometry t = 0 .. n_poses - 2  (pose t -> pose t+1)
    next n_obs factors                landmark observations in file order (pose i -> landmark j)
    last n_poses factors              bearing-range only: heading hold on every pose

Linear model (``Point2`` variables)::

    PriorFactorPoint2(0, (0, 0), prior)                   error  r_0 - 0
    BetweenFactorPoint2(t, t+1, odom_t, Σ_odom)           error  (r_{t+1} - r_t) - odom_t
    BetweenFactorPoint2(i, n_poses + j, (m1, m2), Σ_lm)   error  (l_j - r_i) - (m1, m2)

Bearing-range (``Pose2`` robots with heading held at 0, ``Point2`` landmarks)::

    PoseTranslationPrior2D(0, (0, 0), prior)
    BetweenFactorPose2(t, t+1, Pose2(dx, dy, 0), diag(Σ_odom, σ_θo²))
    BearingRangeFactor2D(i, n_poses + j, Rot2(bearing), range, Σ_lm)   noise order (bearing, range)
    PoseRotationPrior2D(i, Rot2(0), σ_θ)                                 every pose

`BetweenFactorPose2` measures in the robot frame of pose t; with heading 0 that is the
global frame the course's odometry is given in. `BearingRangeFactor2D` wraps the bearing
residual itself (``Rot2`` local coordinates). See `GtsamConfig.heading_sigma` for why the
heading is held by a soft 1e-6 rad prior.
"""

from __future__ import annotations

from typing import NamedTuple

import gtsam
import numpy as np

from native.schema import Dataset

from .config import HEADING_SIGMA, PriorWeight
from .keys import landmark_key
from .noise import noise_models
from .values import values_from_state


class FactorGraph(NamedTuple):
    """A built graph and where its factor kinds sit."""

    graph: gtsam.NonlinearFactorGraph
    """The factor graph (integer keys, see `slam_gtsam.keys`)."""
    n_measurement_factors: int
    """Factors ``0 .. n_measurement_factors - 1`` are the course's measurements in row order
    (prior, odometry, observations), ``1 + n_odom + n_obs`` of them."""
    n_heading_factors: int
    """Heading holds after them (``n_poses`` for bearing-range, 0 for linear)."""


def build_graph(
    dataset: Dataset,
    prior: PriorWeight = "unit",
    *,
    heading_sigma: float = HEADING_SIGMA,
    odometry_heading_sigma: float = HEADING_SIGMA,
) -> FactorGraph:
    """Build the factor graph of ``dataset`` (layout in the module docstring).

    Parameters
    ----------
    dataset : Dataset
    prior : {'unit', 'odom'}
        Weight of the prior on pose 0.
    heading_sigma, odometry_heading_sigma : float
        Bearing-range heading hold [rad] (`GtsamConfig` fields of the same names).

    Returns
    -------
    FactorGraph
    """
    noise = noise_models(dataset, prior, heading_sigma, odometry_heading_sigma)
    graph = gtsam.NonlinearFactorGraph()
    add = graph.add
    n_poses = dataset.n_poses
    pose_keys = dataset.pose_idx.tolist()
    landmark_keys = np.asarray(landmark_key(dataset.landmark_idx, n_poses)).tolist()
    if dataset.model == "bearing_range":
        add(gtsam.PoseTranslationPrior2D(0, np.zeros(2), noise.prior))
        between, odometry = gtsam.BetweenFactorPose2, noise.odometry
        for t, (dx, dy) in enumerate(dataset.odom.tolist()):
            add(between(t, t + 1, gtsam.Pose2(dx, dy, 0.0), odometry))
        bearing_range, landmark = gtsam.BearingRangeFactor2D, gtsam.Rot2
        for i, j, (bearing, rng) in zip(
            pose_keys, landmark_keys, dataset.measurements.tolist(), strict=True
        ):
            add(bearing_range(i, j, landmark(bearing), rng, noise.landmark))
        rotation_prior, zero, heading = gtsam.PoseRotationPrior2D, gtsam.Rot2(0.0), noise.heading
        assert heading is not None  # noise_models gives Pose2 graphs a heading model
        for i in range(n_poses):
            add(rotation_prior(i, zero, heading))
        n_heading = n_poses
    else:
        add(gtsam.PriorFactorPoint2(0, np.zeros(2), noise.prior))
        between_points, odometry = gtsam.BetweenFactorPoint2, noise.odometry
        for t, d in enumerate(np.ascontiguousarray(dataset.odom)):
            add(between_points(t, t + 1, d, odometry))
        landmark_noise = noise.landmark
        for i, j, m in zip(
            pose_keys, landmark_keys, np.ascontiguousarray(dataset.measurements), strict=True
        ):
            add(between_points(i, j, m, landmark_noise))
        n_heading = 0
    n_measurements = 1 + dataset.n_odometry + dataset.n_observations
    assert graph.size() == n_measurements + n_heading, (graph.size(), n_measurements, n_heading)
    return FactorGraph(graph, n_measurements, n_heading)


def course_cost(dataset: Dataset, graph: gtsam.NonlinearFactorGraph, x: np.ndarray) -> float:
    """The project's cost Σ‖whitened residual‖² at state ``x`` (n_cols,), from GTSAM.

    ``2 · graph.error`` at ``x`` with every heading exactly 0, so the heading holds add
    nothing and the odometry rows are the course's: the same number for the linear and the
    bearing-range graph as the course's cost formula.
    """
    return 2.0 * float(graph.error(values_from_state(dataset, x)))
