"""Trajectory metrics against ground truth, as ``evo`` reports them, and TUM export.

ATE (absolute trajectory error): the estimate is first aligned to the ground truth by the
SE(2) motion minimizing the squared position error (Umeyama / Horn, no scale), then::

    ate_k = || R p_k + t - g_k ||                              [m]

RPE (relative pose error) over pose pairs ``(k, k + delta)``, ``k = 0, delta, 2 delta, ...``
(evo's consecutive pairs, `rpe_pairs`)::

    E_k = (g_k^{-1} g_{k+delta})^{-1} (p_k^{-1} p_{k+delta})
    rpe_trans_k = || t(E_k) ||  [m],   rpe_rot_k = |theta(E_k)|  [rad]

Each as `ErrorStats` (rmse, mean, median, std, min, max, like ``evo_ape`` / ``evo_rpe``).
The APE rotation is ``|wrap(theta_k + theta_T - g_theta_k)|`` after the same alignment (evo's
``angle_rad``). TUM files hold ``timestamp tx ty tz qx qy qz qw`` per line; planar poses are
written with ``z = 0`` and the yaw quaternion ``(0, 0, sin(theta/2), cos(theta/2))``, so
``evo`` reads them.

Reference: S. Umeyama, "Least-squares estimation of transformation parameters between two
point patterns", IEEE TPAMI 13(4), 1991; J. Sturm et al., "A benchmark for the evaluation of
RGB-D SLAM systems", IROS 2012 (ATE, RPE, the TUM format); M. Grupp, evo (2017).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io.estimate_text import tum_lines as tum_lines
from ..io.write import atomic_write
from . import se2


@dataclass(frozen=True)
class ErrorStats:
    """Statistics of a set of non-negative errors (evo's ``stats``)."""

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    n: int
    """Number of errors."""

    @staticmethod
    def of(errors: np.ndarray) -> ErrorStats:
        """Statistics of ``errors`` (k,)."""
        e = np.asarray(errors, dtype=float).ravel()
        if e.size == 0:
            raise ValueError("no errors to summarize")
        return ErrorStats(
            rmse=float(np.sqrt(np.mean(e**2))),
            mean=float(np.mean(e)),
            median=float(np.median(e)),
            std=float(np.std(e)),
            min=float(np.min(e)),
            max=float(np.max(e)),
            n=int(e.size),
        )


def align_se2(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Pose ``(x, y, theta)`` (3,) of the SE(2) motion ``T`` minimizing
    ``sum ||T(p_k) - g_k||^2`` over positions ``estimate[:, :2]``, ``truth[:, :2]``."""
    p = np.asarray(estimate, dtype=float)[:, :2]
    g = np.asarray(truth, dtype=float)[:, :2]
    if p.shape != g.shape or p.shape[0] < 2:
        raise ValueError(f"need matching trajectories of >= 2 poses, got {p.shape}, {g.shape}")
    mp, mg = p.mean(axis=0), g.mean(axis=0)
    H = (p - mp).T @ (g - mg)  # sum p g^T of the centred points
    theta = np.arctan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1])
    t = mg - se2.rotation(theta) @ mp
    return np.array([t[0], t[1], theta])


def ate(estimate: np.ndarray, truth: np.ndarray) -> ErrorStats:
    """Absolute trajectory error [m] after `align_se2`."""
    T = align_se2(estimate, truth)
    aligned = se2.transform_from(
        np.broadcast_to(T, (len(estimate), 3)), np.asarray(estimate)[:, :2]
    )
    return ErrorStats.of(np.linalg.norm(aligned - np.asarray(truth)[:, :2], axis=1))


def ate_rotation(estimate: np.ndarray, truth: np.ndarray) -> ErrorStats:
    """Absolute heading error ``|wrap(theta_k + theta_T - g_theta_k)|`` [rad] after
    `align_se2` (evo's APE ``--pose_relation angle_rad``)."""
    T = align_se2(estimate, truth)
    e = se2.wrap_angle(np.asarray(estimate)[:, 2] + T[2] - np.asarray(truth)[:, 2])
    return ErrorStats.of(np.abs(e))


def rpe_pairs(n: int, delta: int, all_pairs: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(k, k + delta)`` of evo's ``filter_pairs_by_index``: consecutive pairs
    from ``k = 0, delta, 2 delta, ...`` (its default, ``evo_rpe --delta N --delta_unit f``)
    or from every ``k`` (``--all_pairs``); arrays (p,), (p,)."""
    if not 1 <= delta < n:
        raise ValueError(f"need a trajectory longer than delta = {delta}, got {n} poses")
    first = np.arange(n - delta) if all_pairs else np.arange(0, n - delta, delta)
    return first, first + delta


def rpe(
    estimate: np.ndarray, truth: np.ndarray, delta: int = 1, *, all_pairs: bool = False
) -> tuple[ErrorStats, ErrorStats]:
    """Relative pose error over the pairs of `rpe_pairs`: (translation [m], rotation [rad])."""
    p, g = np.asarray(estimate, dtype=float), np.asarray(truth, dtype=float)
    if p.shape != g.shape:
        raise ValueError(f"need matching trajectories, got {p.shape} and {g.shape}")
    i, j = rpe_pairs(len(p), delta, all_pairs)
    rel_p = se2.between(p[i], p[j])
    rel_g = se2.between(g[i], g[j])
    E = se2.between(rel_g, rel_p)
    return ErrorStats.of(np.linalg.norm(E[:, :2], axis=1)), ErrorStats.of(np.abs(E[:, 2]))


@dataclass(frozen=True)
class TrajectoryErrors:
    """ATE and RPE of one estimate against ground truth, as ``evo_ape -a`` and ``evo_rpe``
    print them."""

    ate_translation: ErrorStats
    """APE translation part after SE(2) alignment [m]."""
    ate_rotation: ErrorStats
    """APE rotation angle after the same alignment [rad]."""
    rpe_translation: ErrorStats
    """RPE translation over pose-index deltas [m]."""
    rpe_rotation: ErrorStats
    """RPE rotation angle [rad]."""
    delta: int
    """Pose-index distance of the RPE pairs."""


def trajectory_errors(estimate: np.ndarray, truth: np.ndarray, delta: int = 1) -> TrajectoryErrors:
    """`TrajectoryErrors` of ``estimate`` (n, 3) against ``truth`` (n, 3), rows matched."""
    trans, rot = rpe(estimate, truth, delta)
    return TrajectoryErrors(ate(estimate, truth), ate_rotation(estimate, truth), trans, rot, delta)


def write_tum(path: str | Path, poses: np.ndarray, timestamps: np.ndarray | None = None) -> Path:
    """Write a TUM trajectory file atomically; returns its path."""
    return atomic_write(path, "\n".join(tum_lines(poses, timestamps)) + "\n")


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(timestamps (n,), poses (n, 3))`` of a planar TUM file (yaw from the quaternion)."""
    data = np.loadtxt(path, ndmin=2)
    if data.shape[1] != 8:
        raise ValueError(f"{path}: TUM lines have 8 values, found {data.shape[1]}")
    yaw = 2.0 * np.arctan2(data[:, 6], data[:, 7])
    return data[:, 0], np.column_stack([data[:, 1], data[:, 2], se2.wrap_angle(yaw)])
