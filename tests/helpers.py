"""Small datasets made inside the tests (never files from elsewhere)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from native.schema.dataset import Dataset, Model, from_arrays
from native.simulate import SimulationConfig, simulate


def random_covariance(rng: np.random.Generator, scale: float, *, full: bool = True) -> np.ndarray:
    """A random SPD 2x2 covariance with standard deviations ~``scale``; correlated if ``full``."""
    sd = scale * rng.uniform(0.5, 2.0, size=2)
    rho = rng.uniform(-0.8, 0.8) if full else 0.0
    return np.array([[sd[0] ** 2, rho * sd[0] * sd[1]], [rho * sd[0] * sd[1], sd[1] ** 2]])


def random_linear_arrays(
    rng: np.random.Generator,
    n_poses: int = 6,
    n_landmarks: int = 4,
    n_observations: int = 15,
    *,
    full_covariance: bool = True,
    sigma_odom_scale: float = 0.05,
    sigma_landmark_scale: float = 0.1,
) -> dict[str, np.ndarray]:
    """Course-schema arrays of a random linear problem; every landmark is observed."""
    assert n_observations >= n_landmarks
    gt_traj = np.cumsum(rng.normal(0.0, 1.0, size=(n_poses, 2)), axis=0)
    gt_landmarks = rng.uniform(-5.0, 5.0, size=(n_landmarks, 2))
    sigma_odom = random_covariance(rng, sigma_odom_scale, full=full_covariance)
    sigma_landmark = random_covariance(rng, sigma_landmark_scale, full=full_covariance)
    odom = np.diff(gt_traj, axis=0) + rng.multivariate_normal(
        np.zeros(2), sigma_odom, size=n_poses - 1
    )
    landmark_idx = np.concatenate(
        [np.arange(n_landmarks), rng.integers(0, n_landmarks, size=n_observations - n_landmarks)]
    )
    rng.shuffle(landmark_idx)
    pose_idx = rng.integers(0, n_poses, size=n_observations)
    measurements = (
        gt_landmarks[landmark_idx]
        - gt_traj[pose_idx]
        + rng.multivariate_normal(np.zeros(2), sigma_landmark, size=n_observations)
    )
    observations = np.column_stack([pose_idx, landmark_idx, measurements]).astype(float)
    return {
        "gt_traj": gt_traj,
        "gt_landmarks": gt_landmarks,
        "odom": odom,
        "observations": observations,
        "sigma_odom": sigma_odom,
        "sigma_landmark": sigma_landmark,
    }


def random_linear_dataset(rng: np.random.Generator, **kwargs: object) -> Dataset:
    """`random_linear_arrays` validated into a `Dataset` named ``random_linear``."""
    return from_arrays(random_linear_arrays(rng, **kwargs), "linear", name="random_linear")  # type: ignore[arg-type]


def tiny_config(
    model: Model,
    rng: np.random.Generator,
    n_poses: int = 8,
    n_landmarks: int = 4,
    full_cov: bool = True,
) -> SimulationConfig:
    """A small `SimulationConfig` whose seed and covariances are drawn from ``rng``.

    A 4 m x 4 m area, 0.4 m steps, a 3 m sensor radius (most poses see most landmarks);
    covariances from `random_covariance` (odometry scale 0.02 m, landmark scale 0.05).
    """
    return SimulationConfig(
        name=f"tiny_{model}",
        model=model,
        n_poses=n_poses,
        n_landmarks=n_landmarks,
        area=(4.0, 4.0),
        step_length=0.4,
        turn_sigma=0.5,
        sensor_radius=3.0,
        sigma_odom=random_covariance(rng, 0.02, full=full_cov),
        sigma_landmark=random_covariance(rng, 0.05, full=full_cov),
        seed=int(rng.integers(2**31)),
    )


def tiny_dataset(
    model: Model,
    rng: np.random.Generator,
    n_poses: int = 8,
    n_landmarks: int = 4,
    full_cov: bool = True,
) -> Dataset:
    """A small simulated dataset of either model (see `tiny_config`), ``r_0 = 0``."""
    return simulate(tiny_config(model, rng, n_poses, n_landmarks, full_cov))


def npz_arrays(dataset: Dataset) -> dict[str, np.ndarray]:
    """Writable copies of ``dataset``'s arrays in the course schema (plus ``model``)."""
    return {k: np.array(v, copy=True) for k, v in dataset.to_npz_dict().items()}


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    """``np.savez`` of ``arrays`` to ``path`` (object arrays are pickled into it)."""
    np.savez(path, **arrays)
    return path


def run_cli(capsys: pytest.CaptureFixture[str], *argv: object) -> tuple[int, str, str]:
    """Run ``slam-xcheck ARGV`` in-process: exit code, stdout, stderr."""
    from compare.cli import main

    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_line_error(code: int, err: str, *fragments: str) -> None:
    """Exit code 2 with exactly one stderr line, no traceback, holding every fragment."""
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
