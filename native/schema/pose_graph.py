"""Schema of a planar SLAM problem with headings: poses (x, y, theta), point landmarks and
three kinds of factors, as read from g2o, TORO, iSAM or GTSAM text files.

Like `native.schema.dataset`, this module holds no math: it is the contract that the native solver
(`native.pose_graph.solver`) and the GTSAM side (`slam_gtsam.pose_graph`) both read, so
`slam_gtsam` may import it. The readers and the writer are in `native.io`.

Indices are 0-based positions in `PoseGraph.pose_ids` / `PoseGraph.landmark_ids` (sorted
file ids), never the file's own ids, which may be sparse and share one id space (g2o).

Noise convention, one for every format: each factor stores its **information matrix**
``Omega = Sigma^{-1}`` in the order of its residual, converted by the reader from whatever
the file stores (g2o and TORO: information, in different entry orders; iSAM: upper-triangular
square-root information ``R`` with ``Omega = R^T R``; GTSAM's ``load2D``: covariance or
standard deviations). The cost::

    chi2 = sum_k  e_k^T Omega_k e_k  =  sum_k || R_k e_k ||^2      (R_k^T R_k = Omega_k)

is twice GTSAM's ``graph.error(values)``. Residual orders: relative pose ``(x, y, theta)``
[m, m, rad]; landmark in the robot frame ``(x, y)`` [m]; bearing-range ``(bearing, range)``
[rad, m].
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from .dataset import DatasetError
from .results import Backend, IterationRecord

Format = Literal["g2o", "toro", "isam", "gtsam"]
"""File formats of `native.io` (see its docstring for the tags and noise conventions)."""

FORMATS: tuple[str, ...] = get_args(Format)

Gauge = Literal["prior", "fixed"]
"""How the gauge freedom (a rigid motion of the whole map) is removed: a tight prior on pose
0 at its initial value (GTSAM's usual ``PriorFactorPose2``), or pose 0 held fixed (g2o's
fixed first vertex: its columns are left out of the system)."""

GAUGES: tuple[str, ...] = get_args(Gauge)

DEFAULT_PRIOR_SIGMA = 1e-6
"""Standard deviation of the gauge prior on each of x, y [m] and theta [rad]: the value the
public reference figures were measured with (``../shared/data/public/README.md``). It moves
pose 0 by ~1e-12 m and adds ~1e-20 to the cost at the optimum."""


class PoseGraphError(DatasetError):
    """A pose-graph file or table that cannot be used; one line, naming file:line when known."""


def _readonly(a: np.ndarray, dtype: type, shape: tuple[int | None, ...], name: str) -> np.ndarray:
    """A read-only copy of ``a`` with ``dtype``; raises ValueError on a shape mismatch."""
    out: np.ndarray = np.array(a, dtype=dtype)
    if out.ndim != len(shape) or any(
        s is not None and s != d for s, d in zip(shape, out.shape, strict=True)
    ):
        raise ValueError(f"{name} has shape {out.shape}, expected {shape}")
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class FactorTable:
    """One kind of factor: ``k`` measurements between a pose and a pose or landmark.

    Which kind is given by the field of `PoseGraph` holding it: `PoseGraph.relative_pose`
    (``d = 3``, ``j`` a pose), `PoseGraph.landmark_xy` and `PoseGraph.bearing_range`
    (``d = 2``, ``j`` a landmark).
    """

    i: np.ndarray
    """Index of the observing pose, shape (k,), int64."""
    j: np.ndarray
    """Index of the other pose (relative pose) or of the landmark, shape (k,), int64."""
    z: np.ndarray
    """Measurements, shape (k, d): ``(x, y, theta)`` of pose j in the frame of pose i
    [m, m, rad]; ``(x, y)`` of the landmark in the frame of pose i [m]; or ``(bearing,
    range)`` relative to the heading of pose i [rad, m]."""
    information: np.ndarray
    """Information matrices ``Omega = Sigma^{-1}``, shape (k, d, d), symmetric positive
    definite, in the order of ``z``."""
    line: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """1-based line of each measurement in its file, shape (k,) (0 for tables not from a
    file); used by error messages."""

    def __post_init__(self) -> None:
        z = np.asarray(self.z, dtype=float)
        k = z.shape[0] if z.ndim == 2 else -1
        d = z.shape[1] if z.ndim == 2 else 0
        object.__setattr__(self, "i", _readonly(self.i, np.int64, (k,), "i"))
        object.__setattr__(self, "j", _readonly(self.j, np.int64, (k,), "j"))
        object.__setattr__(self, "z", _readonly(z, float, (None, d), "z"))
        object.__setattr__(
            self, "information", _readonly(self.information, float, (k, d, d), "information")
        )
        line = self.line if len(self.line) else np.zeros(k, dtype=np.int64)
        object.__setattr__(self, "line", _readonly(line, np.int64, (k,), "line"))

    @property
    def size(self) -> int:
        """Number of measurements ``k``."""
        return int(self.z.shape[0])

    @property
    def dim(self) -> int:
        """Residual dimension ``d`` (3 or 2)."""
        return int(self.z.shape[1])

    @staticmethod
    def empty(dim: int) -> FactorTable:
        """A table with no measurements of residual dimension ``dim``."""
        return FactorTable(
            i=np.zeros(0, dtype=np.int64),
            j=np.zeros(0, dtype=np.int64),
            z=np.zeros((0, dim)),
            information=np.zeros((0, dim, dim)),
        )


@dataclass(frozen=True)
class PoseGraphLayout:
    """Column order of the tangent (update) vector: 3 columns per pose, then 2 per landmark.

    ``delta = [dx0, dy0, dtheta0, dx1, ..., dlx0, dly0, ...]``; a pose's ``(dx, dy)`` are in
    its own frame (GTSAM's right perturbation ``pose * Expmap(delta)``).
    """

    n_poses: int
    """Number of poses (3 columns each)."""
    n_landmarks: int
    """Number of landmarks (2 columns each)."""

    @property
    def n_cols(self) -> int:
        """``3 n_poses + 2 n_landmarks``."""
        return 3 * self.n_poses + 2 * self.n_landmarks

    def pose_columns(self, i: np.ndarray) -> np.ndarray:
        """First column of each pose index in ``i``; shape of ``i``."""
        return 3 * np.asarray(i, dtype=np.int64)

    def landmark_columns(self, j: np.ndarray) -> np.ndarray:
        """First column of each landmark index in ``j``; shape of ``j``."""
        return 3 * self.n_poses + 2 * np.asarray(j, dtype=np.int64)

    def split(self, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``delta (n_cols,)`` as pose steps (n_poses, 3) and landmark steps (n_landmarks, 2)."""
        delta = np.asarray(delta, dtype=float).reshape(-1)
        if delta.shape != (self.n_cols,):
            raise ValueError(f"step has {delta.size} entries, layout expects {self.n_cols}")
        n3 = 3 * self.n_poses
        return delta[:n3].reshape(-1, 3).copy(), delta[n3:].reshape(-1, 2).copy()

    def join(self, pose_steps: np.ndarray, landmark_steps: np.ndarray) -> np.ndarray:
        """``delta (n_cols,)`` from pose steps (n_poses, 3) and landmark steps
        (n_landmarks, 2): the inverse of `split`."""
        poses = np.asarray(pose_steps, dtype=float)
        landmarks = np.asarray(landmark_steps, dtype=float)
        for name, steps, shape in (
            ("pose", poses, (self.n_poses, 3)),
            ("landmark", landmarks, (self.n_landmarks, 2)),
        ):
            if steps.size != shape[0] * shape[1]:
                raise ValueError(f"{name} steps have shape {steps.shape}, layout expects {shape}")
        return np.concatenate([poses.ravel(), landmarks.ravel()])


@dataclass(frozen=True, eq=False)
class PoseGraph:
    """A planar SLAM problem with headings, as a file describes it.

    Factor tables and initial values are read-only arrays; nothing here is ever mutated.
    """

    pose_ids: np.ndarray
    """File id of each pose, shape (n_poses,), int64, strictly increasing."""
    landmark_ids: np.ndarray
    """File id of each landmark, shape (n_landmarks,), int64, strictly increasing."""
    poses: np.ndarray | None
    """Initial values from the file's vertex lines, shape (n_poses, 3) ``(x, y, theta)``
    [m, m, rad]; None when the file has none (then the solvers initialize by chaining the
    relative-pose measurements, `native.pose_graph.initialization.chain_poses`)."""
    landmarks: np.ndarray | None
    """Initial landmark positions, shape (n_landmarks, 2) [m]; None when the file has none
    (each landmark is then placed from its first measurement)."""
    relative_pose: FactorTable
    """Relative-pose factors (odometry and loop closures), ``d = 3``, in file order."""
    landmark_xy: FactorTable
    """Landmark-in-robot-frame factors (g2o ``EDGE_SE2_XY``, iSAM ``LANDMARK``), ``d = 2``."""
    bearing_range: FactorTable
    """Bearing-range factors relative to the heading (``BR``; GTSAM's reading of
    ``LANDMARK`` in victoria_park.txt), ``d = 2``."""
    gauge: Gauge = "prior"
    """How pose 0 (the pose with the smallest id) anchors the map."""
    prior_sigma: float = DEFAULT_PRIOR_SIGMA
    """Standard deviation of the gauge prior [m, m, rad] (``gauge='prior'`` only)."""
    source_format: Format | None = None
    """Format the graph was read from; None for a graph built in code."""
    path: Path | None = None
    """File it was read from."""
    notes: tuple[str, ...] = ()
    """Remarks of the reader (ignored tags, missing vertices)."""

    def __post_init__(self) -> None:
        n = len(np.asarray(self.pose_ids))
        m = len(np.asarray(self.landmark_ids))
        object.__setattr__(self, "pose_ids", _readonly(self.pose_ids, np.int64, (n,), "pose_ids"))
        object.__setattr__(
            self, "landmark_ids", _readonly(self.landmark_ids, np.int64, (m,), "landmark_ids")
        )
        if self.poses is not None:
            object.__setattr__(self, "poses", _readonly(self.poses, float, (n, 3), "poses"))
        if self.landmarks is not None:
            object.__setattr__(
                self, "landmarks", _readonly(self.landmarks, float, (m, 2), "landmarks")
            )
        if self.gauge not in GAUGES:
            raise ValueError(f"gauge must be one of {', '.join(GAUGES)}, got {self.gauge!r}")
        if not self.prior_sigma > 0.0:
            raise ValueError(f"prior_sigma must be > 0, got {self.prior_sigma}")
        for name, table, dim, upper in (
            ("relative_pose", self.relative_pose, 3, n),
            ("landmark_xy", self.landmark_xy, 2, m),
            ("bearing_range", self.bearing_range, 2, m),
        ):
            if table.size and table.dim != dim:
                raise ValueError(f"{name} has residual dimension {table.dim}, expected {dim}")
            if table.size and not (
                table.i.min() >= 0
                and table.i.max() < n
                and table.j.min() >= 0
                and table.j.max() < upper
            ):
                raise ValueError(f"{name} has indices out of range")

    @property
    def n_poses(self) -> int:
        """Number of poses."""
        return int(self.pose_ids.shape[0])

    @property
    def n_landmarks(self) -> int:
        """Number of landmarks."""
        return int(self.landmark_ids.shape[0])

    @property
    def n_factors(self) -> int:
        """Measurement factors (the gauge prior not counted)."""
        return self.relative_pose.size + self.landmark_xy.size + self.bearing_range.size

    @property
    def layout(self) -> PoseGraphLayout:
        """Column order of the tangent vector."""
        return PoseGraphLayout(self.n_poses, self.n_landmarks)

    @property
    def n_rows(self) -> int:
        """Rows of the whitened system: 3 for the prior (if any), then 3 or 2 per factor."""
        prior = 3 if self.gauge == "prior" else 0
        return (
            prior
            + 3 * self.relative_pose.size
            + 2 * (self.landmark_xy.size + self.bearing_range.size)
        )

    @property
    def name(self) -> str:
        """The file's stem, or ``pose_graph``."""
        return self.path.stem if self.path is not None else "pose_graph"

    def summary(self) -> str:
        """One line: sizes and the format."""
        return (
            f"{self.name}: {self.n_poses} poses, {self.n_landmarks} landmarks, "
            f"{self.relative_pose.size} relative-pose, {self.landmark_xy.size} landmark-xy, "
            f"{self.bearing_range.size} bearing-range factors"
            + (f" ({self.source_format})" if self.source_format else "")
        )


@dataclass(frozen=True, eq=False)
class PoseGraphEstimate:
    """An optimized pose graph from either backend, in one shape for side-by-side checks."""

    backend: Backend
    """Pipeline that produced it."""
    method: str
    """Optimizer and linear solver, e.g. ``gn/cholmod`` (native, ``+g2o`` for g2o's residual
    convention) or ``gn/colamd/multifrontal_cholesky`` (GTSAM)."""
    poses: np.ndarray
    """Estimated poses (n_poses, 3) ``(x, y, theta)`` [m, m, rad], theta in [-pi, pi]."""
    landmarks: np.ndarray
    """Estimated landmarks (n_landmarks, 2) [m]."""
    cost: float
    """Final ``chi2 = sum ||R e||^2`` (twice GTSAM's error), gauge prior included."""
    initial_cost: float
    """``chi2`` at the initial values."""
    iterations: int
    """Linear solves (native) or optimizer iterations (GTSAM)."""
    converged: bool
    """Whether a convergence test ended the run."""
    trace: tuple[IterationRecord, ...] = ()
    """Per-iteration records."""
    timings: Mapping[str, float] = field(default_factory=dict)
    """Seconds per phase, and ``total``."""
    notes: tuple[str, ...] = ()
    """Remarks (a cost increase, an iteration cap); the reader's are in `PoseGraph.notes`."""

    def __post_init__(self) -> None:
        n = np.asarray(self.poses).shape[0]
        m = np.asarray(self.landmarks).shape[0]
        object.__setattr__(self, "poses", _readonly(self.poses, float, (n, 3), "poses"))
        object.__setattr__(self, "landmarks", _readonly(self.landmarks, float, (m, 2), "landmarks"))
        object.__setattr__(self, "trace", tuple(self.trace))
        object.__setattr__(self, "timings", dict(self.timings))

    @property
    def label(self) -> str:
        """``backend:method``."""
        return f"{self.backend}:{self.method}"

    def to_json_dict(self, *, include_estimate: bool = True) -> dict[str, Any]:
        """Plain-JSON form (NaN becomes None), the shape of `native.schema.dataset.Result`'s plus
        ``initial_cost`` and ``poses`` (n, 3) instead of ``trajectory``."""
        out: dict[str, Any] = {
            "backend": self.backend,
            "method": self.method,
            "cost": _json_float(self.cost),
            "initial_cost": _json_float(self.initial_cost),
            "iterations": self.iterations,
            "converged": self.converged,
            "timings": {k: float(v) for k, v in self.timings.items()},
            "notes": list(self.notes),
            "trace": [r.to_json_dict() for r in self.trace],
        }
        if include_estimate:
            out["poses"] = self.poses.tolist()
            out["landmarks"] = self.landmarks.tolist()
        return out


def _json_float(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None
