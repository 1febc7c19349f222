"""One planar least-squares problem for every check: typed variables, typed factors, and the
exact whitened linearization the checks judge estimates in.

The course model (robot positions and landmarks, prior/displacement/landmark or
bearing-range factors) and every pose graph (poses with headings and landmarks,
relative-pose, landmark-in-frame and bearing-range factors) become a `Problem`; agreement,
optimality and the faults' separation are written once over it (`compare.checks`). A new
kind of variable (an SE(3) pose) is one more `VariableKind` with its tangent width and its
``local`` (``a ⊖ b``); a new factor is one more `FactorKind` in its builder::

    chi2(x)   = sum_k ||r_k(x)||^2                 r_k = W_k (z_k - h_k(x)), whitened
    A(x) dx  ~= b(x),  b = r(x)                    one exact Gauss-Newton system
    a ⊖ b     = per variable: a - b (positions, landmarks), Log(b^-1 a) (SE(2) poses)

Reference: the whitened metric ``||A (a ⊖ b)||`` is the Mahalanobis distance of the two
estimates under the Gauss-Newton covariance ``(AᵀA)⁻¹``, in units of one standard
deviation (e.g. Dellaert & Kaess, "Factor Graphs for Robot Perception", 2017, §2).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse

VariableKind = Literal["position", "pose", "landmark"]
"""``position``: a robot position (x, y) without heading (the course); ``pose``: an SE(2)
pose (x, y, θ); ``landmark``: a point (x, y)."""

FactorKind = Literal[
    "prior",
    "displacement",
    "landmark",
    "bearing_range",
    "relative_pose",
    "landmark_in_frame",
]
"""``prior`` on the first pose (the course's unit prior, a pose graph's gauge prior);
``displacement`` (course odometry ``r[t+1] - r[t]``); ``landmark`` (course linear ``l - r``);
``bearing_range`` (course global bearing and range, or a pose graph's robot-frame bearing
and range); ``relative_pose`` (``BetweenFactorPose2``, g2o ``EDGE_SE2``);
``landmark_in_frame`` (a landmark in the robot's frame, g2o ``EDGE_SE2_XY``)."""

TANGENT_WIDTH: dict[VariableKind, int] = {"position": 2, "pose": 3, "landmark": 2}
"""Columns of one variable of each kind in the tangent (update) vector."""


@dataclass(frozen=True)
class VariableBlock:
    """All variables of one kind, contiguous in the tangent vector."""

    kind: VariableKind
    """What they are."""
    count: int
    """How many."""
    first_column: int
    """Column of the first one's first component in ``A`` (-1 when none is a column)."""
    fixed: int = 0
    """Leading variables of this block that are no unknowns (a fixed gauge pose 0): they
    have no columns, and ``first_column`` is that of variable ``fixed``."""

    @property
    def width(self) -> int:
        """Tangent columns per variable."""
        return TANGENT_WIDTH[self.kind]


@dataclass(frozen=True)
class FactorBlock:
    """All factors of one kind, contiguous in the rows of ``A``."""

    kind: FactorKind
    """What they measure."""
    count: int
    """How many."""
    first_row: int
    """Row of the first factor's first component."""
    rows: int
    """Rows per factor (the measurement's dimension)."""


@dataclass(frozen=True, eq=False)
class Estimate:
    """Values of every variable: poses (or positions) and landmarks, as arrays.

    ``poses`` is (n, 2) for the course's positions and (n, 3) ``(x, y, θ)`` for SE(2) poses
    [m, m, rad]; ``landmarks`` is (m, 2) [m].
    """

    poses: np.ndarray
    landmarks: np.ndarray
    label: str = ""
    """Who produced it (``native:gn/cholmod``)."""

    @classmethod
    def of(cls, result: object) -> Estimate:
        """From a course `native.schema.dataset.Result` or a `PoseGraphEstimate`."""
        poses = getattr(result, "poses", None)
        if poses is None:
            poses = result.trajectory  # type: ignore[attr-defined]
        label = str(getattr(result, "label", ""))
        return cls(np.asarray(poses, float), np.asarray(result.landmarks, float), label)  # type: ignore[attr-defined]

    @property
    def finite(self) -> bool:
        """Every value is finite."""
        return bool(np.all(np.isfinite(self.poses)) and np.all(np.isfinite(self.landmarks)))


Linearize = Callable[[Estimate], tuple[scipy.sparse.csr_array, np.ndarray]]
"""``estimate -> (A, b)``: the exact whitened system there, ``b = r`` (the whitened residual,
so that ``A dx ~= b`` is the Gauss-Newton step and ``||b||^2`` is chi2)."""


@dataclass(frozen=True, eq=False)
class Problem:
    """A planar least-squares problem: variables, factors, and its exact linearization."""

    name: str
    """The dataset or file."""
    variables: tuple[VariableBlock, VariableBlock]
    """The poses (``position`` or ``pose``), then the landmarks."""
    factors: tuple[FactorBlock, ...]
    """Every factor kind present, in row order."""
    n_rows: int
    """Rows of ``A``."""
    n_cols: int
    """Columns of ``A`` (tangent dimension, less a fixed gauge's columns)."""
    linearize: Linearize
    """The exact whitened system at an estimate (native's formulas with the exact
    derivatives, cross-checked factor by factor against GTSAM's own ``linearize`` by the
    linearization check)."""
    convention: str = "exact"
    """Which cost this is (``course``, ``gtsam`` residual of relative poses)."""
    measured: np.ndarray | None = None
    """``|W_k| |z_k|`` per row (n_rows,): the whitened magnitude of each measurement, an
    operand of its residual whose rounding `compare.checks.optimality` bounds (a bearing
    stored as ``z + 2π·10⁵`` rounds at that size); None counts it as 0."""

    @property
    def poses(self) -> VariableBlock:
        """The pose (or position) block."""
        return self.variables[0]

    @property
    def landmarks(self) -> VariableBlock:
        """The landmark block."""
        return self.variables[1]

    def check(self, estimate: Estimate) -> None:
        """Raise ``ValueError`` (one line) unless ``estimate`` fits this problem."""
        p, lm = self.poses, self.landmarks
        want = ((p.count, p.width if p.kind == "pose" else 2), (lm.count, 2))
        got = (estimate.poses.shape, estimate.landmarks.shape)
        if got != want:
            raise ValueError(
                f"{estimate.label or 'estimate'} has poses {got[0]} and landmarks {got[1]}, "
                f"{self.name} expects {want[0]} and {want[1]}: not the same problem"
            )

    def local(self, a: Estimate, b: Estimate) -> np.ndarray:
        """``a ⊖ b`` (n_cols,): the tangent step at ``b`` that reaches ``a`` (poses
        ``Log(b⁻¹ a)`` in b's frame, positions and landmarks ``a - b``), a fixed gauge's
        columns left out."""
        self.check(a)
        self.check(b)
        if self.poses.kind == "pose":
            from native.pose_graph import se2

            steps = se2.local(b.poses, a.poses)
        else:
            steps = a.poses - b.poses
        steps = steps[self.poses.fixed :]
        return np.concatenate([steps.ravel(), (a.landmarks - b.landmarks).ravel()])

    def state(self, estimate: Estimate) -> np.ndarray:
        """The estimate's values in column order (n_cols,): the magnitudes whose rounding
        `compare.checks.optimality` bounds (headings in rad)."""
        poses = estimate.poses[self.poses.fixed :]
        return np.concatenate([poses.ravel(), estimate.landmarks.ravel()])

    def summary(self) -> str:
        """``name: 100 pose, 20 landmark; 99 relative_pose, 300 landmark_in_frame``."""
        v = ", ".join(f"{b.count} {b.kind}" for b in self.variables if b.count)
        f = ", ".join(f"{b.count} {b.kind}" for b in self.factors if b.count)
        return f"{self.name}: {v}; {f}"
