"""Trajectory metrics against ground truth, as ``evo`` reports them, and TUM export.

ATE (absolute trajectory error): the estimate is first aligned to the ground truth by the
SE(2) motion minimizing the squared position error (Umeyama / Horn, no scale), then::

    ate_k = || R p_k + t - g_k ||                              [m]

RPE (relative pose error) over pose pairs ``(k, k + delta)``::

    E_k = (g_k^{-1} g_{k+delta})^{-1} (p_k^{-1} p_{k+delta})
    rpe_trans_k = || t(E_k) ||  [m],   rpe_rot_k = |theta(E_k)|  [rad]

Each as `ErrorStats` (rmse, mean, median, std, min, max, like ``evo_ape`` / ``evo_rpe``).
TUM files hold ``timestamp tx ty tz qx qy qz qw`` per line; planar poses are written with
``z = 0`` and the yaw quaternion ``(0, 0, sin(theta/2), cos(theta/2))``, so ``evo`` reads them.

Reference: S. Umeyama, "Least-squares estimation of transformation parameters between two
point patterns", IEEE TPAMI 13(4), 1991; J. Sturm et al., "A benchmark for the evaluation of
RGB-D SLAM systems", IROS 2012 (ATE, RPE, the TUM format); M. Grupp, evo (2017).
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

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


def rpe(estimate: np.ndarray, truth: np.ndarray, delta: int = 1) -> tuple[ErrorStats, ErrorStats]:
    """Relative pose error over ``(k, k + delta)``: (translation [m], rotation [rad])."""
    p, g = np.asarray(estimate, dtype=float), np.asarray(truth, dtype=float)
    if p.shape != g.shape or not 1 <= delta < len(p):
        raise ValueError(f"need matching trajectories longer than delta = {delta}")
    rel_p = se2.between(p[:-delta], p[delta:])
    rel_g = se2.between(g[:-delta], g[delta:])
    E = se2.between(rel_g, rel_p)
    return ErrorStats.of(np.linalg.norm(E[:, :2], axis=1)), ErrorStats.of(np.abs(E[:, 2]))


def tum_lines(poses: np.ndarray, timestamps: np.ndarray | None = None) -> list[str]:
    """TUM lines of planar ``poses`` (n, 3); timestamps default to the pose index [s]."""
    poses = np.asarray(poses, dtype=float)
    stamps = np.arange(len(poses), dtype=float) if timestamps is None else np.asarray(timestamps)
    half = 0.5 * poses[:, 2]
    return [
        f"{t!r} {x!r} {y!r} 0.0 0.0 0.0 {qz!r} {qw!r}"
        for t, x, y, qz, qw in zip(
            stamps.tolist(),
            poses[:, 0].tolist(),
            poses[:, 1].tolist(),
            np.sin(half).tolist(),
            np.cos(half).tolist(),
            strict=True,
        )
    ]


def write_tum(path: str | Path, poses: np.ndarray, timestamps: np.ndarray | None = None) -> Path:
    """Write a TUM trajectory file atomically; returns its path."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write("\n".join(tum_lines(poses, timestamps)) + "\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(timestamps (n,), poses (n, 3))`` of a planar TUM file (yaw from the quaternion)."""
    data = np.loadtxt(path, ndmin=2)
    if data.shape[1] != 8:
        raise ValueError(f"{path}: TUM lines have 8 values, found {data.shape[1]}")
    yaw = 2.0 * np.arctan2(data[:, 6], data[:, 7])
    return data[:, 0], np.column_stack([data[:, 1], data[:, 2], se2.wrap_angle(yaw)])
