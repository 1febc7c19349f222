"""Per-pose and per-landmark differences of an estimate from the optimum, in one gauge.

The estimate is first moved by one rigid motion ``T`` (SE(2)), so that differences do not
count the gauge (the whole map's free placement)::

    align='pose0'   T = opt_0 * est_0^{-1}      (pose 0 on the optimum's pose 0)
    align='se2'     T = argmin sum_k ||T(p_k) - o_k||^2   (Umeyama over the positions)
    align='none'    T = identity                (the course model: its prior fixes the frame)

then ``position_k = ||T est_k - opt_k||`` [m], ``heading_k = |wrap(theta(T est_k) -
theta(opt_k))|`` [rad] and landmarks ``||T(l_j) - l*_j||`` [m]. The worst are ranked by
``max(position [m], heading [rad])`` (1 rad counted as 1 m).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np

from native.pose_graph import se2
from native.pose_graph.trajectory_metrics import align_se2

Align = Literal["pose0", "se2", "none"]
"""How the gauge is fixed before differencing."""

ALIGNS: tuple[str, ...] = get_args(Align)

WORST_SHOWN = 5
"""Variables named in the report, worst first."""


@dataclass(frozen=True)
class Difference:
    """One variable's difference from the optimum."""

    kind: Literal["pose", "landmark"]
    """Which kind of variable."""
    id: int
    """Its id in the problem file (course: its index)."""
    position: float
    """Position difference [m]."""
    heading: float | None
    """Wrapped heading difference [rad]; None for landmarks and course poses."""

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "kind": self.kind,
            "id": self.id,
            "position": self.position,
            "heading": self.heading,
        }

    def text(self) -> str:
        """``pose 17: 0.52 m, 0.031 rad``."""
        heading = "" if self.heading is None else f", {self.heading:.3g} rad"
        return f"{self.kind} {self.id}: {self.position:.3g} m{heading}"


@dataclass(frozen=True)
class Differences:
    """Every variable's difference, summarized."""

    align: Align
    """Gauge fixing used."""
    max_position: float
    """Largest pose position difference [m]."""
    max_heading: float
    """Largest pose heading difference [rad] (0 without headings)."""
    max_landmark: float
    """Largest landmark difference [m] (0 without landmarks)."""
    worst: tuple[Difference, ...]
    """The `WORST_SHOWN` worst variables, worst first."""

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "align": self.align,
            "max_pose_position": self.max_position,
            "max_pose_heading": self.max_heading,
            "max_landmark": self.max_landmark,
            "worst": [d.to_json_dict() for d in self.worst],
        }


def gauge_motion(estimate: np.ndarray, optimum: np.ndarray, align: Align) -> np.ndarray:
    """``T`` (3,) of the module docstring for poses ``(n, 3)``."""
    if align == "none" or len(estimate) == 0:
        return np.zeros(3)
    if align == "se2":
        return align_se2(estimate, optimum) if len(estimate) >= 2 else np.zeros(3)
    return se2.compose(optimum[0], se2.inverse(estimate[0]))


def differences(
    poses: np.ndarray,
    landmarks: np.ndarray,
    optimum_poses: np.ndarray,
    optimum_landmarks: np.ndarray,
    *,
    pose_ids: np.ndarray,
    landmark_ids: np.ndarray,
    align: Align,
    headings: bool = True,
) -> Differences:
    """`Differences` of ``(poses (n, 3), landmarks (m, 2))`` from the optimum's.

    ``headings=False`` (the course model, whose poses are positions) passes poses with a
    zero third column and reports no heading.
    """
    T = gauge_motion(poses, optimum_poses, align)
    moved = se2.compose(np.broadcast_to(T, poses.shape), poses)
    position = np.linalg.norm(moved[:, :2] - optimum_poses[:, :2], axis=1)
    heading = np.abs(se2.wrap_angle(moved[:, 2] - optimum_poses[:, 2])) if headings else None
    lm_moved = se2.transform_from(np.broadcast_to(T, (len(landmarks), 3)), landmarks)
    lm = np.linalg.norm(lm_moved - optimum_landmarks, axis=1) if len(landmarks) else np.zeros(0)
    pose_score = position if heading is None else np.maximum(position, heading)
    score = np.concatenate([pose_score, lm])
    order = np.argsort(-score, kind="stable")[:WORST_SHOWN]
    worst = []
    n = len(poses)
    for k in order.tolist():
        if k < n:
            h = None if heading is None else float(heading[k])
            worst.append(Difference("pose", int(pose_ids[k]), float(position[k]), h))
        else:
            worst.append(Difference("landmark", int(landmark_ids[k - n]), float(lm[k - n]), None))
    return Differences(
        align=align,
        max_position=float(position.max(initial=0.0)),
        max_heading=0.0 if heading is None else float(heading.max(initial=0.0)),
        max_landmark=float(lm.max(initial=0.0)),
        worst=tuple(worst),
    )
