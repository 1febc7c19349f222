"""Small planar pose graphs made inside the tests."""

from __future__ import annotations

import numpy as np

from native.pose_graph import se2
from native.schema.pose_graph import FactorTable, Gauge, PoseGraph


def random_information(rng: np.random.Generator, k: int, sigmas: np.ndarray) -> np.ndarray:
    """``k`` correlated SPD information matrices with standard deviations ~``sigmas``."""
    d = len(sigmas)
    out = np.empty((k, d, d))
    for n in range(k):
        q, _ = np.linalg.qr(rng.normal(size=(d, d)))
        cov = q @ np.diag((sigmas * rng.uniform(0.5, 2.0, d)) ** 2) @ q.T
        info = np.linalg.inv(cov)
        out[n] = 0.5 * (info + info.T)  # exactly symmetric, as files store it
    return out


def random_pose_graph(
    rng: np.random.Generator,
    n_poses: int = 12,
    n_landmarks: int = 5,
    *,
    loops: int = 4,
    gauge: Gauge = "prior",
    bearing_range: bool = True,
    noise: float = 0.05,
) -> tuple[PoseGraph, np.ndarray, np.ndarray]:
    """A noisy random graph with odometry, loop closures and both landmark factors, and its
    ground truth ``(poses, landmarks)``; vertices are a perturbed truth."""
    steps = np.column_stack(
        [rng.uniform(0.5, 1.5, n_poses - 1), rng.normal(0, 0.3, (n_poses - 1, 2))]
    )
    steps[:, 1] *= 0.2
    truth = np.zeros((n_poses, 3))
    for t in range(1, n_poses):
        truth[t] = se2.compose(truth[t - 1], steps[t - 1])
    lms = truth[rng.integers(0, n_poses, n_landmarks), :2] + rng.normal(0, 2.0, (n_landmarks, 2))
    pairs = [(t, t + 1) for t in range(n_poses - 1)]
    pairs += [tuple(sorted(rng.choice(n_poses, 2, replace=False))) for _ in range(loops)]
    i = np.array([p[0] for p in pairs])
    j = np.array([p[1] for p in pairs])
    z = se2.compose(
        se2.between(truth[i], truth[j]), se2.expmap(noise * rng.normal(size=(len(i), 3)))
    )
    rel = FactorTable(i, j, z, random_information(rng, len(i), np.full(3, noise or 0.05)))
    obs_i = np.concatenate(
        [np.arange(n_landmarks) % n_poses, rng.integers(0, n_poses, 2 * n_landmarks)]
    )
    obs_l = np.concatenate([np.arange(n_landmarks), rng.integers(0, n_landmarks, 2 * n_landmarks)])
    local = se2.transform_to(truth[obs_i], lms[obs_l])
    xy = FactorTable(
        obs_i,
        obs_l,
        local + noise * rng.normal(size=local.shape),
        random_information(rng, len(obs_i), np.full(2, noise or 0.05)),
    )
    if bearing_range:
        b = np.column_stack([np.arctan2(local[:, 1], local[:, 0]), np.hypot(*local.T)])
        br = FactorTable(
            obs_i,
            obs_l,
            b + noise * rng.normal(size=b.shape),
            random_information(rng, len(obs_i), np.full(2, noise or 0.05)),
        )
    else:
        br = FactorTable.empty(2)
    graph = PoseGraph(
        pose_ids=np.arange(n_poses),
        landmark_ids=np.arange(n_landmarks),
        poses=se2.retract(truth, 0.05 * rng.normal(size=truth.shape)),
        landmarks=lms + 0.1 * rng.normal(size=lms.shape),
        relative_pose=rel,
        landmark_xy=xy,
        bearing_range=br,
        gauge=gauge,
    )
    return graph, truth, lms


def drifting_corridor(
    n_poses: int = 300,
    loops: int = 10,
    walk: float = 0.6,
    seed: int = 0,
    loop_information: float = 100.0,
    weak_link: int | None = None,
) -> PoseGraph:
    """A corridor walked out and back (``n_poses``), ``loops`` closures between the two legs,
    and vertices chained from the odometry with a heading random walk of ``walk`` rad per
    step: a start rotated far from the closures. Gauss-Newton raises chi2 at its first step
    from there; Levenberg-Marquardt needs over a hundred accepted steps (150 for the
    defaults, measured), to a local minimum (chi2 ~6709; the certificate's escape finds the
    optimum, chi2 ~0.63: tests/test_agreement_lm.py). ``weak_link=k`` gives odometry edge
    ``k`` information 1e-30 I (still positive definite: a valid file): with ``k = 10``
    GTSAM's Gauss-Newton then raises ``IndeterminantLinearSystemException`` at its first
    iteration, while
    Levenberg-Marquardt solves it on both backends (48 iterations, measured)."""
    rng = np.random.default_rng(seed)
    half = n_poses // 2
    steps = np.tile([1.0, 0.0, 0.0], (n_poses - 1, 1))
    steps[half - 1] = [0.0, 0.0, np.pi]  # turn round
    steps[:, 2] += 0.002 * np.sin(np.arange(n_poses - 1) / 20)
    truth = np.zeros((n_poses, 3))
    start = np.zeros((n_poses, 3))
    for t in range(1, n_poses):
        truth[t] = se2.compose(truth[t - 1], steps[t - 1])
        start[t] = se2.compose(
            start[t - 1], steps[t - 1] + np.array([0.0, 0.0, rng.normal(0, walk)])
        )
    closures = [int((k + 1) * half / (loops + 1)) for k in range(loops)]
    i = np.concatenate([np.arange(n_poses - 1), closures])
    j = np.concatenate([np.arange(1, n_poses), [n_poses - 1 - c for c in closures]])
    z = se2.between(truth[i], truth[j]) + 0.01 * rng.normal(size=(i.size, 3))
    odometry = np.diag([100.0, 100.0, 400.0])
    information = np.array([odometry] * (n_poses - 1) + [loop_information * np.eye(3)] * loops)
    if weak_link is not None:
        information[weak_link] = 1e-30 * np.eye(3)
    return PoseGraph(
        pose_ids=np.arange(n_poses),
        landmark_ids=np.zeros(0, dtype=np.int64),
        poses=start,
        landmarks=np.zeros((0, 2)),
        relative_pose=FactorTable(i, j, z, information),
        landmark_xy=FactorTable.empty(2),
        bearing_range=FactorTable.empty(2),
        gauge="prior",
    )
