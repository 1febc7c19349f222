"""The simulation itself: `SimulationConfig` (everything that decides a dataset), the
ground-truth trajectories (`random_walk`, `loop`), landmark placement and visibility
(`place_landmarks`, `observed_pairs`), the measurements and their noise, and `simulate`, which
draws them in the order that `native.simulate` documents.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
from scipy.spatial import cKDTree

from ..schema.dataset import MODELS, Dataset, Model, from_arrays

Trajectory = Literal["random_walk", "loop"]
"""Shape of the ground-truth trajectory."""

TRAJECTORIES: tuple[str, ...] = get_args(Trajectory)

Covariance = tuple[tuple[float, float], tuple[float, float]]
"""A 2×2 covariance as nested tuples (hashable, so configs stay frozen values)."""

LOOP_FILL = 0.7
"""Fraction of the area's width and height spanned by the loop's ellipse: leaves room for
landmarks outside the loop as well as inside."""

RADIUS_MARGIN = 1e-9
"""Relative margin by which a placed landmark lies inside the sensor's range interval, so
that the observation search (a different distance computation) is sure to find it."""

MAX_CANDIDATES_PER_LANDMARK = 10_000
"""Landmark candidates drawn per landmark before giving up (acceptance below 0.01 %)."""

_ELLIPSE_SAMPLES = 4096
"""Polyline points used to parametrize the loop's ellipse by arc length."""


def _covariance(value: object, name: str) -> Covariance:
    sigma = np.asarray(value, dtype=float)
    if sigma.size == 4:
        sigma = sigma.reshape(2, 2)
    if sigma.shape != (2, 2):
        raise ValueError(f"{name} must be 2x2 (or 4 numbers), got shape {sigma.shape}")
    if not np.all(np.isfinite(sigma)):
        raise ValueError(f"{name} has non-finite entries: {sigma.tolist()}")
    if sigma[0, 1] != sigma[1, 0]:
        raise ValueError(f"{name} is not symmetric: {sigma.tolist()}")
    if np.linalg.eigvalsh(sigma)[0] <= 0.0:
        raise ValueError(f"{name} is not positive definite: {sigma.tolist()}")
    return ((float(sigma[0, 0]), float(sigma[0, 1])), (float(sigma[1, 0]), float(sigma[1, 1])))


@dataclass(frozen=True)
class SimulationConfig:
    """Everything that decides a simulated dataset; equal configs give identical arrays.

    Covariances may be given as any 2×2 array-like (or 4 numbers, row-major); they are
    stored as nested tuples. Invalid values raise `ValueError` with a one-line message.
    """

    model: Model = "linear"
    """Landmark measurement model: ``linear`` (``l - r``) or ``bearing_range``."""
    trajectory: Trajectory = "random_walk"
    """``random_walk`` (smoothly turning, reflected at the area's edges) or ``loop`` (an
    ellipse walked round at constant speed, revisiting its start every lap)."""
    n_poses: int = 100
    """Number of robot positions."""
    n_landmarks: int = 20
    """Number of landmarks."""
    area: tuple[float, float] = (10.0, 5.0)
    """Width and height of the rectangle holding trajectory and landmarks [m] (before the
    shift that puts the first pose at the origin)."""
    step_length: float = 0.1
    """Distance between consecutive poses [m] (exact for the loop; for the random walk a
    step that hits the area's edge is reflected and may come out shorter)."""
    turn_sigma: float = 0.2
    """Standard deviation of the random walk's heading change per step [rad]; 0 walks
    straight (until reflected). Unused by the loop."""
    sensor_radius: float = 2.0
    """Landmarks within this distance of a pose are observed from it [m]."""
    min_range: float = 0.25
    """Landmarks closer than this to a pose are not observed from it [m] (a sensor's blind
    zone). A bearing-range observation from a few centimetres makes the problem
    non-convex: the bearing swings by radians for centimetres of position error. Measured
    on a 25 803-observation simulation with no blind zone (the closest at 9 mm): native
    Gauss-Newton and GTSAM stopped 2.6 cm apart at costs 0.3 % apart; with 0.1 m or 0.25 m
    they agree to 4e-9 m or better (8k to 89k observations). The default is 5 σ of the
    default range noise, so a measured range is practically never reflected (see above).
    The committed datasets use 0, as the course files do."""
    max_observations_per_pose: int | None = None
    """Keep only the nearest this many landmarks of each pose; None keeps all in range."""
    sigma_odom: Covariance = ((1e-4, 0.0), (0.0, 1e-4))
    """Odometry covariance [m²], SPD, full (correlated) allowed. The default, 1 cm per axis
    per step, is the order of the course files'."""
    sigma_landmark: Covariance = ((0.0025, 0.0), (0.0, 0.0025))
    """Landmark-measurement covariance, SPD, full allowed: [m²] for ``linear``,
    (bearing [rad], range [m]) for ``bearing_range``. The default, 0.05 per component, is
    the course's ``2d_nonlinear`` noise and sensible for both models."""
    seed: int = 0
    """Seed of `numpy.random.default_rng`."""
    name: str = "simulated"
    """Name of the resulting dataset (the file stem when saved by `regenerate`)."""

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"model must be one of {', '.join(MODELS)}, got {self.model!r}")
        if self.trajectory not in TRAJECTORIES:
            raise ValueError(
                f"trajectory must be one of {', '.join(TRAJECTORIES)}, got {self.trajectory!r}"
            )
        for field_name, minimum in (("n_poses", 1), ("n_landmarks", 1), ("seed", 0)):
            value = getattr(self, field_name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
                raise ValueError(f"{field_name} must be an integer, got {value!r}")
            if value < minimum:
                raise ValueError(f"{field_name} must be >= {minimum}, got {value}")
            object.__setattr__(self, field_name, int(value))
        cap = self.max_observations_per_pose
        if cap is not None:
            if not isinstance(cap, (int, np.integer)) or isinstance(cap, bool) or cap < 1:
                raise ValueError(f"max_observations_per_pose must be None or >= 1, got {cap!r}")
            object.__setattr__(self, "max_observations_per_pose", int(cap))
        area = tuple(float(a) for a in np.asarray(self.area, dtype=float).reshape(-1))
        if len(area) != 2 or not all(np.isfinite(a) and a > 0 for a in area):
            raise ValueError(f"area must be two positive numbers (width, height), got {self.area}")
        object.__setattr__(self, "area", area)
        for field_name in ("step_length", "sensor_radius"):
            value = float(getattr(self, field_name))
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{field_name} must be positive, got {value}")
            object.__setattr__(self, field_name, value)
        min_range = float(self.min_range)
        if not (np.isfinite(min_range) and 0 <= min_range < self.sensor_radius):
            raise ValueError(
                f"min_range must be >= 0 and below sensor_radius {self.sensor_radius}, "
                f"got {min_range}"
            )
        object.__setattr__(self, "min_range", min_range)
        turn = float(self.turn_sigma)
        if not (np.isfinite(turn) and turn >= 0):
            raise ValueError(f"turn_sigma must be >= 0, got {turn}")
        object.__setattr__(self, "turn_sigma", turn)
        object.__setattr__(self, "sigma_odom", _covariance(self.sigma_odom, "sigma_odom"))
        object.__setattr__(
            self, "sigma_landmark", _covariance(self.sigma_landmark, "sigma_landmark")
        )
        if self.trajectory == "loop":
            perimeter = _ellipse_perimeter(*_loop_axes(self.area))
            length = (self.n_poses - 1) * self.step_length
            if length < perimeter:
                raise ValueError(
                    f"loop does not close: {self.n_poses - 1} steps of {self.step_length} m "
                    f"cover {length:.3g} m, one lap is {perimeter:.3g} m; add poses or lengthen "
                    "the step"
                )


# --------------------------------------------------------------------------------------
# Trajectories
# --------------------------------------------------------------------------------------


def _fold(u: np.ndarray, width: float) -> np.ndarray:
    """Reflect coordinates into [0, width] (a triangle wave: continuous, piecewise isometric)."""
    return width - np.abs(np.mod(u, 2.0 * width) - width)


def random_walk(config: SimulationConfig, rng: np.random.Generator) -> np.ndarray:
    """Smoothly turning walk from the area's centre, reflected at its edges.

    Heading ``theta_t = sum_{s <= t} dtheta_s`` with ``dtheta ~ N(0, turn_sigma²)``, the
    first step along +x; steps of ``step_length`` along the heading.

    Returns
    -------
    ndarray, shape (n_poses, 2)
        Positions in the area ``[0, w] x [0, h]`` [m].
    """
    width, height = config.area
    turns = rng.normal(0.0, config.turn_sigma, size=config.n_poses - 1)
    turns[:1] = 0.0
    heading = np.cumsum(turns)
    steps = config.step_length * np.column_stack([np.cos(heading), np.sin(heading)])
    start = np.array([[width / 2, height / 2]])
    unfolded = np.vstack([start, start + np.cumsum(steps, axis=0)])
    return np.column_stack([_fold(unfolded[:, 0], width), _fold(unfolded[:, 1], height)])


def _loop_axes(area: tuple[float, float]) -> tuple[float, float]:
    return LOOP_FILL * area[0] / 2.0, LOOP_FILL * area[1] / 2.0


def _ellipse_polyline(a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """Angles and cumulative arc length of a closed ellipse polyline."""
    phi = np.linspace(0.0, 2.0 * np.pi, _ELLIPSE_SAMPLES + 1)
    seg = np.hypot(np.diff(a * np.cos(phi)), np.diff(b * np.sin(phi)))
    return phi, np.concatenate([[0.0], np.cumsum(seg)])


def _ellipse_perimeter(a: float, b: float) -> float:
    return float(_ellipse_polyline(a, b)[1][-1])


def loop(config: SimulationConfig) -> np.ndarray:
    """An ellipse round the area's centre walked counter-clockwise at constant speed.

    Starts at the ellipse's right-most point and passes it again every lap (``LOOP_FILL``
    of the area). Consecutive poses are ``step_length`` apart along the curve.

    Returns
    -------
    ndarray, shape (n_poses, 2)
        Positions in the area ``[0, w] x [0, h]`` [m].
    """
    a, b = _loop_axes(config.area)
    phi, arc = _ellipse_polyline(a, b)
    s = np.mod(np.arange(config.n_poses) * config.step_length, arc[-1])
    angle = np.interp(s, arc, phi)
    centre = np.array(config.area) / 2.0
    return centre + np.column_stack([a * np.cos(angle), b * np.sin(angle)])


# --------------------------------------------------------------------------------------
# Observations
# --------------------------------------------------------------------------------------


def nearest_in_range(
    tree: cKDTree, points: np.ndarray, k: int, min_range: float, max_range: float
) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest tree points of each point at a distance in ``[min_range, max_range]``.

    Parameters
    ----------
    tree : scipy.spatial.cKDTree
        Over ``n`` points.
    points : ndarray, shape (m, 2)
    k : int
    min_range, max_range : float
        [m]

    Returns
    -------
    distance : ndarray, shape (m, k)
        Ascending per row; ``inf`` where fewer than ``k`` points are in range [m].
    index : ndarray of int64, shape (m, k)
        Tree indices; ``n`` where ``distance`` is ``inf``.
    """
    m = len(points)
    inner = np.zeros(m, dtype=np.int64)
    if min_range > 0.0:
        closer = np.nextafter(min_range, 0.0)  # query_ball_point counts distance <= r
        inner = np.asarray(tree.query_ball_point(points, closer, return_length=True))
    width = k + int(inner.max(initial=0))
    distance, index = tree.query(points, k=width, distance_upper_bound=max_range)
    distance, index = distance.reshape(m, width), index.reshape(m, width)
    columns = inner[:, None] + np.arange(k)  # skip each row's points closer than min_range
    distance = np.take_along_axis(distance, columns, axis=1)
    index = np.take_along_axis(index, columns, axis=1).astype(np.int64)
    distance[distance < min_range] = np.inf  # rounding at the boundary: never keep one
    index[~np.isfinite(distance)] = tree.n
    return distance, index


def place_landmarks(
    trajectory: np.ndarray, config: SimulationConfig, rng: np.random.Generator
) -> np.ndarray:
    """Landmarks uniform in the part of the area that some pose of ``trajectory`` sees.

    Rejection sampling: batches of ``max(2 n_landmarks, 256)`` uniform candidates in the
    area, keeping those with a pose at a distance in ``[min_range, sensor_radius]`` (shrunk
    by `RADIUS_MARGIN`), until ``n_landmarks`` are kept (the first ones, in draw order).

    Parameters
    ----------
    trajectory : ndarray, shape (n_poses, 2)
        Positions in the area ``[0, w] x [0, h]`` [m].
    config : SimulationConfig
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (n_landmarks, 2)
        [m], area coordinates.

    Raises
    ------
    ValueError
        When fewer than one candidate in `MAX_CANDIDATES_PER_LANDMARK` is accepted: the
        sensor discs cover almost none of the area.
    """
    tree = cKDTree(trajectory)
    near = (1.0 + RADIUS_MARGIN) * config.min_range
    reach = (1.0 - RADIUS_MARGIN) * config.sensor_radius
    batch = max(2 * config.n_landmarks, 256)
    budget = MAX_CANDIDATES_PER_LANDMARK * config.n_landmarks
    kept: list[np.ndarray] = []
    n_kept = n_drawn = 0
    while n_kept < config.n_landmarks and n_drawn < budget:
        candidates = rng.uniform((0.0, 0.0), config.area, size=(batch, 2))
        distance, _ = nearest_in_range(tree, candidates, 1, near, reach)
        accepted = candidates[np.isfinite(distance[:, 0])]
        kept.append(accepted)
        n_kept += accepted.shape[0]
        n_drawn += batch
    if n_kept < config.n_landmarks:
        raise ValueError(
            f"only {n_kept} of {n_drawn} landmark candidates lie within sensor_radius "
            f"{config.sensor_radius} m of the trajectory; enlarge the radius or shrink the area"
        )
    return np.concatenate(kept)[: config.n_landmarks]


def observed_pairs(
    trajectory: np.ndarray,
    landmarks: np.ndarray,
    sensor_radius: float,
    max_per_pose: int | None = None,
    min_range: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Which pose observes which landmark (see the module docstring). Vectorized.

    Parameters
    ----------
    trajectory : ndarray, shape (n_poses, 2)
    landmarks : ndarray, shape (n_landmarks, 2)
        Each seen by some pose (as `place_landmarks` draws them).
    sensor_radius : float
        Largest observed distance [m].
    max_per_pose : int, optional
        Keep each pose's nearest ``max_per_pose`` landmarks only.
    min_range : float
        Smallest observed distance [m].

    Returns
    -------
    pose_idx, landmark_idx : ndarray of int64, shape (n_obs,)
        Sorted by pose, then landmark; every landmark appears at least once.

    Raises
    ------
    ValueError
        Naming landmarks that no pose sees at a distance in ``[min_range, sensor_radius]``.
    """
    n_poses, n_landmarks = len(trajectory), len(landmarks)
    pose_tree, landmark_tree = cKDTree(trajectory), cKDTree(landmarks)
    if max_per_pose is None:
        pairs = pose_tree.sparse_distance_matrix(
            landmark_tree, sensor_radius, output_type="ndarray"
        )
        pairs = pairs[pairs["v"] >= min_range]
        pose_idx, landmark_idx = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
    else:
        k = min(max_per_pose, n_landmarks)
        distance, nearest = nearest_in_range(landmark_tree, trajectory, k, min_range, sensor_radius)
        found = np.isfinite(distance)
        pose_idx = np.broadcast_to(np.arange(n_poses, dtype=np.int64)[:, None], (n_poses, k))
        pose_idx, landmark_idx = pose_idx[found], nearest[found]
    seen = np.zeros(n_landmarks, dtype=bool)
    seen[landmark_idx] = True
    unseen = np.flatnonzero(~seen)
    if unseen.size:
        distance, nearest = nearest_in_range(
            pose_tree, landmarks[unseen], 1, min_range, sensor_radius
        )
        if not np.all(np.isfinite(distance)):
            far = unseen[~np.isfinite(distance[:, 0])]
            raise ValueError(f"landmarks {far[:10].tolist()} are not in range of any pose")
        pose_idx = np.concatenate([pose_idx, nearest[:, 0]])
        landmark_idx = np.concatenate([landmark_idx, unseen])
    order = np.argsort(pose_idx * n_landmarks + landmark_idx)  # pairs are unique
    return pose_idx[order], landmark_idx[order]


def _correlated_noise(rng: np.random.Generator, sigma: Covariance, n: int) -> np.ndarray:
    """``n`` draws of N(0, sigma), shape (n, 2): ``L @ z`` with ``z ~ N(0, I)`` and
    ``L = [[l00, 0], [l10, l11]]`` the lower Cholesky factor.

    Written out element by element instead of LAPACK and a BLAS product, so the bits do
    not depend on the BLAS build or its threads (the committed datasets must regenerate
    identically)::

        l00 = sqrt(s00),  l10 = s10 / l00,  l11 = sqrt(s11 - l10^2)
    """
    (s00, _), (s10, s11) = sigma
    l00 = np.sqrt(s00)
    l10 = s10 / l00
    l11 = np.sqrt(s11 - l10 * l10)
    z = rng.standard_normal((n, 2))
    return np.column_stack([l00 * z[:, 0], l10 * z[:, 0] + l11 * z[:, 1]])


def true_measurements(model: Model, relative: np.ndarray) -> np.ndarray:
    """Noise-free measurements of landmarks at ``relative = l - r``, shape (n, 2).

    ``linear``: ``relative`` itself [m]; ``bearing_range``: ``(atan2(dy, dx) in (-pi, pi]
    [rad], ||relative|| [m])``.
    """
    if model == "linear":
        return relative.copy()
    return np.column_stack(
        [np.arctan2(relative[:, 1], relative[:, 0]), np.hypot(relative[:, 0], relative[:, 1])]
    )


# --------------------------------------------------------------------------------------
# Simulation
# --------------------------------------------------------------------------------------


def simulate(config: SimulationConfig) -> Dataset:
    """Draw a dataset (see the module docstring for every step and its order).

    Parameters
    ----------
    config : SimulationConfig

    Returns
    -------
    Dataset
        Validated by `native.schema.dataset.from_arrays`, named ``config.name``; ``r_0 = 0``.
    """
    rng = np.random.default_rng(config.seed)
    trajectory = random_walk(config, rng) if config.trajectory == "random_walk" else loop(config)
    landmarks = place_landmarks(trajectory, config, rng)
    origin = trajectory[0].copy()
    trajectory, landmarks = trajectory - origin, landmarks - origin
    pose_idx, landmark_idx = observed_pairs(
        trajectory,
        landmarks,
        config.sensor_radius,
        config.max_observations_per_pose,
        config.min_range,
    )
    odom = np.diff(trajectory, axis=0) + _correlated_noise(
        rng, config.sigma_odom, config.n_poses - 1
    )
    relative = landmarks[landmark_idx] - trajectory[pose_idx]
    measurements = true_measurements(config.model, relative) + _correlated_noise(
        rng, config.sigma_landmark, pose_idx.size
    )
    if config.model == "bearing_range":
        measurements[:, 1] = np.abs(measurements[:, 1])
    arrays = {
        "gt_traj": trajectory,
        "gt_landmarks": landmarks,
        "odom": odom,
        "observations": np.column_stack([pose_idx, landmark_idx, measurements]),
        "sigma_odom": np.array(config.sigma_odom),
        "sigma_landmark": np.array(config.sigma_landmark),
    }
    return from_arrays(arrays, config.model, name=config.name)
