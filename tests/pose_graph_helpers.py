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
