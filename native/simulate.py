"""Simulated 2D SLAM datasets in the course schema, and the project's own datasets.

A simulation draws, in this order and all from one ``np.random.default_rng(seed)``:

1. the ground-truth trajectory (``random_walk``: heading changes, then steps; ``loop``: no
   draws, an ellipse walked at constant speed);
2. the landmarks, uniform in the observable part of the area (see below);
3. odometry noise, then measurement noise, each ``L @ n`` with ``n ~ N(0, I)`` and
   ``L`` the lower Cholesky factor of the covariance (full, correlated covariances work),
   computed element-wise so that the result does not depend on the BLAS.

Measurements follow the project's models (see `native.schema.dataset`)::

    odom_t  = r_{t+1} - r_t + e_o,                      e_o ~ N(0, sigma_odom)
    linear:         z = l - r + e_l,                    e_l ~ N(0, sigma_landmark)
    bearing_range:  z = (atan2(ly - ry, lx - rx), ||l - r||) + e_l

The true bearing lies in (-pi, pi]; the *measured* bearing is not wrapped after adding
noise, exactly like the course file (some fall below -pi), so a solver that forgets to wrap
its bearing residual is visibly wrong. A measured range that noise makes negative is
reflected (``|range|``): a range sensor reports a distance. This only happens for a
landmark within a few sigma of the robot.

Pose ``i`` observes landmark ``j`` when ``min_range <= ||l_j - r_i|| <= sensor_radius``;
with ``max_observations_per_pose`` only the nearest ones are kept. Every landmark is
observed, so the dataset always validates (an unobserved landmark makes the system
rank-deficient):

- landmarks are drawn uniformly from the part of the area that some pose can see (uniform
  candidates in the area, those no pose could see rejected; batches of candidates come
  from the same generator, so the result is still a function of the seed);
- a landmark that the cap removes from every pose that sees it is observed once, from its
  nearest pose that can see it (which then exceeds the cap by one).

Observations are sorted by pose, then landmark, like the course files.

Finally all positions are shifted so that the first pose is at the origin: the prior of the
least-squares problem anchors ``r_0`` at 0, and ground truth must agree with it.

Determinism: the same `SimulationConfig` gives the same dataset, to this guarantee —

- integers and structure exactly: shapes, which pose observes which landmark, in which
  order (the index columns of ``observations`` are exact integers stored as floats);
- floats to within `REGENERATION_MAX_ULP` units in the last place, on any machine. numpy
  picks SIMD loops for ``arctan2``, ``hypot``, ``sin``/``cos`` at run time (AVX-512, AVX2,
  baseline), and they round differently by an ULP or so: a file written on an AVX-512
  machine and regenerated on an AVX2-only one differs in ~2 % of its bearings by 1-2 ULP
  (≤ 8.9e-16 rad);
- bit for bit only on the same numpy build and CPU kind. ``python -m native.simulate
  --verify data/`` checks that stronger property for maintenance (it says by how many
  ULP each key differs); the tests check the guarantee above.

Regenerate the committed datasets with ``python -m native.simulate --regenerate data/``.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, get_args

import numpy as np
from scipy.spatial import cKDTree

from .schema.dataset import MODELS, Dataset, Model, from_arrays, save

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


# --------------------------------------------------------------------------------------
# The project's own datasets
# --------------------------------------------------------------------------------------

PROJECT_DATASETS: Mapping[str, SimulationConfig] = {
    "sim_linear": SimulationConfig(
        name="sim_linear",
        model="linear",
        trajectory="random_walk",
        n_poses=300,
        n_landmarks=40,
        area=(6.0, 4.0),
        step_length=0.1,
        turn_sigma=0.25,
        sensor_radius=1.5,
        sigma_odom=((4e-4, 1.5e-4), (1.5e-4, 1e-4)),
        sigma_landmark=((0.01, -0.006), (-0.006, 0.02)),
        min_range=0.0,
        seed=3,
    ),
    "sim_linear_loop": SimulationConfig(
        name="sim_linear_loop",
        model="linear",
        trajectory="loop",
        n_poses=250,
        n_landmarks=50,
        area=(6.0, 4.0),
        step_length=0.1,
        sensor_radius=1.3,
        sigma_odom=((2.5e-4, -1e-4), (-1e-4, 1e-4)),
        sigma_landmark=((4e-3, 2.4e-3), (2.4e-3, 9e-3)),
        min_range=0.0,
        seed=1,
    ),
    "sim_bearing_range": SimulationConfig(
        name="sim_bearing_range",
        model="bearing_range",
        trajectory="random_walk",
        n_poses=150,
        n_landmarks=20,
        area=(10.0, 5.0),
        step_length=0.12,
        turn_sigma=0.25,
        sensor_radius=3.5,
        sigma_odom=((1e-4, -4e-5), (-4e-5, 4e-5)),
        sigma_landmark=((0.0025, 0.0012), (0.0012, 0.0064)),
        min_range=0.0,
        seed=3,
    ),
}
"""The datasets committed to ``data/`` (file ``data/<name>.npz``), by name. See
``data/README.md`` for why each covariance is what it is."""


def regenerate(directory: str | Path, names: Sequence[str] | None = None) -> list[Path]:
    """Write `PROJECT_DATASETS` (all, or ``names``) to ``directory/<name>.npz``.

    Returns
    -------
    list of Path
        The files written.
    """
    chosen = _chosen(names)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    return [save(simulate(PROJECT_DATASETS[n]), directory / f"{n}.npz") for n in chosen]


def _chosen(names: Sequence[str] | None) -> list[str]:
    chosen = list(PROJECT_DATASETS) if names is None else list(names)
    unknown = [n for n in chosen if n not in PROJECT_DATASETS]
    if unknown:
        raise ValueError(
            f"unknown project dataset(s) {', '.join(unknown)}; known: {', '.join(PROJECT_DATASETS)}"
        )
    return chosen


REGENERATION_MAX_ULP = 4
"""Largest difference, in units in the last place, between a float of a committed dataset
and the same float regenerated on another machine (measured: 1 ULP between AVX-512 and
AVX2 builds of numpy's ``arctan2``; 4 leaves room for a chain of such functions)."""


def ulp_difference(actual: np.ndarray, expected: np.ndarray) -> int:
    """Largest distance between matching floats, in units in the last place of ``expected``.

    Parameters
    ----------
    actual, expected : ndarray of float64, the same shape

    Returns
    -------
    int
        0 for bit-identical arrays; a huge number when a sign or a non-finite value differs.
    """
    x = np.ascontiguousarray(actual, dtype=np.float64)
    y = np.ascontiguousarray(expected, dtype=np.float64)
    if x.shape != y.shape:
        raise ValueError(f"shapes differ: {x.shape} and {y.shape}")
    if not np.array_equal(np.isfinite(x), np.isfinite(y)) or np.any(
        (np.signbit(x) != np.signbit(y)) & (x != y)
    ):
        return 2**63 - 1
    # Same sign: the magnitudes' bit patterns are ordered like the floats themselves.
    a = np.abs(x).view(np.int64)
    b = np.abs(y).view(np.int64)
    finite = np.isfinite(x)
    return int(np.max(np.abs(a[finite] - b[finite]), initial=0))


def dataset_differences(
    actual: Mapping[str, np.ndarray], expected: Mapping[str, np.ndarray]
) -> dict[str, str]:
    """Per key, how ``actual`` differs from ``expected`` (empty: bit-identical).

    Values are one-line descriptions: ``"missing"``, ``"shape (3, 2) != (4, 2)"``,
    ``"3 ULP"`` (floats), ``"differs"`` (anything else).
    """
    out: dict[str, str] = {}
    for key in sorted(set(actual) | set(expected)):
        if key not in actual or key not in expected:
            out[key] = "missing" if key not in actual else "unexpected"
            continue
        a, b = np.asarray(actual[key]), np.asarray(expected[key])
        if a.shape != b.shape or a.dtype != b.dtype:
            out[key] = f"shape {a.shape} {a.dtype} != {b.shape} {b.dtype}"
        elif a.dtype.kind == "f":
            ulp = ulp_difference(a, b)
            if ulp:
                out[key] = f"{ulp} ULP"
        elif not np.array_equal(a, b):
            out[key] = "differs"
    return out


def verify(directory: str | Path, names: Sequence[str] | None = None) -> dict[str, dict[str, str]]:
    """Regenerate `PROJECT_DATASETS` (all, or ``names``) in memory and compare them bit for
    bit with ``directory/<name>.npz``: per dataset, `dataset_differences` (empty: identical)."""
    chosen = _chosen(names)
    out = {}
    for name in chosen:
        with np.load(Path(directory) / f"{name}.npz", allow_pickle=False) as npz:
            committed = {k: npz[k] for k in npz.files}
        out[name] = dataset_differences(simulate(PROJECT_DATASETS[name]).to_npz_dict(), committed)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m native.simulate (--regenerate DIR | --verify DIR) [NAME ...]``.

    ``--verify`` exits 0 when every file regenerates bit for bit, 1 otherwise (printing by
    how many ULP each key differs), 2 for a missing file or an unknown name.
    """
    parser = argparse.ArgumentParser(
        prog="python -m native.simulate",
        description="Regenerate the project's simulated datasets (data/), or check that "
        "they regenerate bit for bit on this machine (a maintenance check: across CPU kinds "
        f"floats may differ by up to {REGENERATION_MAX_ULP} ULP, see native.simulate).",
    )
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--regenerate", metavar="DIR", type=Path, help="write the files to DIR")
    mode.add_argument("--verify", metavar="DIR", type=Path, help="compare with DIR's files")
    parser.add_argument("names", nargs="*", help="datasets (default: all)")
    args = parser.parse_args(argv)
    try:
        if args.verify is not None:
            report = verify(args.verify, args.names or None)
        else:
            paths = regenerate(args.regenerate, args.names or None)
    except (ValueError, OSError) as exc:
        parser.error(" ".join(str(exc).split()))
    if args.verify is None:
        for path in paths:
            print(f"wrote {path}")
        return 0
    for name, differences in report.items():
        detail = ", ".join(f"{k}: {v}" for k, v in differences.items())
        print(f"{name}: {'bit-identical' if not differences else 'differs (' + detail + ')'}")
    return 0 if not any(report.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
