"""The simulator, the committed datasets in data/, and ``slam-xcheck simulate``."""

from __future__ import annotations

import dataclasses
import re
import shlex
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.linalg
from conftest import DATA_DIR
from helpers import tiny_dataset

from compare.cli import main as cli_main
from native.course.linear_system import build_linear_system
from native.course.noise import sqrt_information
from native.schema.dataset import REQUIRED_KEYS, load
from native.simulate import (
    PROJECT_DATASETS,
    REGENERATION_MAX_ULP,
    SimulationConfig,
    main,
    observed_pairs,
    regenerate,
    simulate,
    ulp_difference,
    verify,
)

MAX_COMMITTED_BYTES = 1_000_000
"""The issue's bound on each committed file."""

NOISE_SAMPLE_RTOL = 0.05
"""Relative tolerance on a sample covariance from ~20k draws (its standard error is
~sqrt(2/n) ~ 1 %; 5 % leaves room for the correlation entries)."""

CHI2_SIGMAS = 5.0
"""A converged cost must lie within this many standard deviations, sqrt(2 (M - N)), of its
chi-squared mean M - N."""

GN_STEP_TOLERANCE = 1e-8
"""Gauss-Newton has converged when the step is below this [m]."""

GN_MAX_ITERATIONS = 25
"""The course file converges in ~10 iterations; the committed bearing-range file must too."""

COVARIANCE_FAULT_MIN_SHIFT = 1e-3
"""A covariance fault must move the linear estimate by at least this [m]: five orders of
magnitude above solver-to-solver spread (~1e-9 m), so no tolerance can hide it."""


def _committed(name: str) -> dict[str, np.ndarray]:
    with np.load(DATA_DIR / f"{name}.npz", allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def _assert_same_arrays(actual: dict[str, np.ndarray], expected: dict[str, np.ndarray]) -> None:
    """The simulator's determinism guarantee (`native.simulate`): keys, shapes, dtypes and
    every integer-valued entry exactly (the index columns, the origin), other floats within
    `REGENERATION_MAX_ULP` (numpy's SIMD transcendental loops differ by CPU kind)."""
    assert sorted(actual) == sorted(expected)
    for key in expected:
        a, b = np.asarray(actual[key]), np.asarray(expected[key])
        assert (a.shape, a.dtype) == (b.shape, b.dtype), key
        if b.dtype.kind != "f":
            np.testing.assert_array_equal(a, b, err_msg=f"key {key!r}")
            continue
        integral = b == np.round(b)
        np.testing.assert_array_equal(a[integral], b[integral], err_msg=f"key {key!r}")
        assert ulp_difference(a, b) <= REGENERATION_MAX_ULP, (key, ulp_difference(a, b))


def _relative(dataset):
    return dataset.gt_landmarks[dataset.landmark_idx] - dataset.gt_traj[dataset.pose_idx]


# --------------------------------------------------------------------------------------
# The committed datasets
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(PROJECT_DATASETS))
def test_committed_dataset_regenerates_identically(name: str) -> None:
    expected = _committed(name)
    _assert_same_arrays(simulate(PROJECT_DATASETS[name]).to_npz_dict(), expected)


def test_regenerate_entry_point_writes_identical_files(tmp_path: Path, capsys) -> None:
    assert main(["--regenerate", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        f"{n}.npz" for n in PROJECT_DATASETS
    )
    assert capsys.readouterr().out.count("wrote ") == len(PROJECT_DATASETS)
    for name in PROJECT_DATASETS:
        with np.load(tmp_path / f"{name}.npz", allow_pickle=False) as npz:
            _assert_same_arrays({k: npz[k] for k in npz.files}, _committed(name))


def test_ulp_difference_counts_units_in_the_last_place() -> None:
    x = np.array([1.0, -2.5, 1e-300, np.pi])
    assert ulp_difference(x, x.copy()) == 0
    assert ulp_difference(np.nextafter(x, np.inf), x) == 1
    assert ulp_difference(np.nextafter(np.nextafter(x, -np.inf), -np.inf), x) == 2
    assert ulp_difference(np.array([-0.0]), np.array([0.0])) == 0
    assert ulp_difference(np.array([-1.0]), np.array([1.0])) > 2**60


def test_verify_reports_bit_differences(tmp_path: Path, capsys) -> None:
    (path,) = regenerate(tmp_path, ["sim_linear"])
    assert verify(tmp_path, ["sim_linear"]) == {"sim_linear": {}}
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["odom"] = np.nextafter(arrays["odom"], np.inf)
    np.savez(path, **arrays)
    assert verify(tmp_path, ["sim_linear"]) == {"sim_linear": {"odom": "1 ULP"}}
    assert main(["--verify", str(tmp_path), "sim_linear"]) == 1
    assert "odom: 1 ULP" in capsys.readouterr().out


def test_regenerate_rejects_unknown_names(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown project dataset"):
        regenerate(tmp_path, ["sim_nope"])


def _readme_commands() -> list[str]:
    text = (DATA_DIR / "README.md").read_text().replace("\\\n", " ")
    return [m.group(1) for m in re.finditer(r"^\s*(slam-xcheck simulate .+)$", text, re.M)]


def test_readme_simulate_commands_reproduce_committed_files(tmp_path: Path, capsys) -> None:
    commands = _readme_commands()
    assert len(commands) == len(PROJECT_DATASETS), commands
    for command in commands:
        argv = shlex.split(command)[1:]
        out = Path(argv[1])
        argv[1] = str(tmp_path / out.name)
        assert cli_main(argv) == 0, command
        with np.load(tmp_path / out.name, allow_pickle=False) as npz:
            _assert_same_arrays({k: npz[k] for k in npz.files}, _committed(out.stem))
    assert "->" in capsys.readouterr().out


@pytest.mark.parametrize("name", sorted(PROJECT_DATASETS))
def test_committed_dataset_is_small_and_in_the_course_schema(name: str) -> None:
    path = DATA_DIR / f"{name}.npz"
    assert path.stat().st_size < MAX_COMMITTED_BYTES
    assert set(_committed(name)) == {*REQUIRED_KEYS, "model"}
    dataset = load(path)
    assert dataset.model_source == "file"
    assert dataset.model == PROJECT_DATASETS[name].model
    assert 100 <= dataset.n_poses <= 500
    assert 10 <= dataset.n_landmarks <= 60
    assert dataset.n_observations <= 5000
    np.testing.assert_array_equal(dataset.gt_traj[0], [0.0, 0.0])


@pytest.mark.parametrize("name", sorted(PROJECT_DATASETS))
def test_committed_covariances_are_anisotropic_and_correlated(name: str) -> None:
    dataset = load(DATA_DIR / f"{name}.npz")
    for sigma in (dataset.sigma_odom, dataset.sigma_landmark):
        std = np.sqrt(np.diag(sigma))
        rho = sigma[0, 1] / (std[0] * std[1])
        eig = np.linalg.eigvalsh(sigma)
        assert abs(rho) >= 0.3, f"correlation {rho:.2f} of {sigma.tolist()}"
        assert eig[1] / eig[0] >= 2.0, f"eigenvalues {eig} of {sigma.tolist()}"
    assert not np.allclose(dataset.sigma_odom, dataset.sigma_landmark)


def test_committed_covariances_differ_between_datasets() -> None:
    configs = list(PROJECT_DATASETS.values())
    odom = {c.sigma_odom for c in configs}
    landmark = {c.sigma_landmark for c in configs}
    assert len(odom) == len(landmark) == len(configs)


@pytest.mark.parametrize("name", ["sim_linear", "sim_linear_loop"])
def test_covariance_fault_changes_linear_estimate(name: str) -> None:
    """Whitening with Σ⁻¹ instead of Σ^{-1/2} equals the right whitening of Σ² (since
    (Σ²)^{-1/2} = Σ⁻¹): on these datasets that moves the estimate visibly."""
    dataset = load(DATA_DIR / f"{name}.npz")
    squared = dataclasses.replace(
        dataset,
        sigma_odom=dataset.sigma_odom @ dataset.sigma_odom,
        sigma_landmark=dataset.sigma_landmark @ dataset.sigma_landmark,
    )
    np.testing.assert_allclose(
        sqrt_information(squared.sigma_landmark),
        np.linalg.inv(dataset.sigma_landmark),
        rtol=1e-10,
    )

    def solve(d):
        a, b = build_linear_system(d)
        return scipy.sparse.linalg.spsolve((a.T @ a).tocsc(), a.T @ b)

    shift = np.abs(solve(squared) - solve(dataset)).max()
    assert shift > COVARIANCE_FAULT_MIN_SHIFT, f"estimate moved only {shift:.2e} m"


def test_linear_loop_revisits_its_start() -> None:
    dataset = load(DATA_DIR / "sim_linear_loop.npz")
    config = PROJECT_DATASETS["sim_linear_loop"]
    later = np.linalg.norm(dataset.gt_traj[10:], axis=1)
    assert later.min() < config.step_length
    # Landmarks seen from the first poses are seen again on a later lap (a loop closure).
    first_lap = dataset.landmark_idx[dataset.pose_idx < 10]
    late = dataset.landmark_idx[dataset.pose_idx > dataset.n_poses // 2]
    assert np.intersect1d(first_lap, late).size > 0


# --------------------------------------------------------------------------------------
# The bearing-range dataset: solvable, and an unwrapped bearing residual shows
# --------------------------------------------------------------------------------------


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def _initial_state(dataset) -> np.ndarray:
    """The course's start: chained odometry; each landmark from its first observation."""
    traj = np.vstack([np.zeros((1, 2)), np.cumsum(dataset.odom, axis=0)])
    first = np.unique(dataset.landmark_idx, return_index=True)[1]
    pose = traj[dataset.pose_idx[first]]
    bearing, rng = dataset.measurements[first].T
    landmarks = pose + rng[:, None] * np.column_stack([np.cos(bearing), np.sin(bearing)])
    return dataset.layout.join(traj, landmarks)


def _whitened_system(dataset, x: np.ndarray, wrap: bool):
    """Dense whitened Jacobian and residual of the bearing-range problem (test oracle)."""
    layout = dataset.layout
    traj, landmarks = layout.split(x)
    n, n_obs, n_cols = dataset.n_poses, dataset.n_observations, layout.n_cols
    jac = np.zeros((dataset.n_rows, n_cols))
    res = np.zeros(dataset.n_rows)
    jac[0:2, 0:2] = np.eye(2)
    res[0:2] = -traj[0]
    w_odom = sqrt_information(dataset.sigma_odom)
    t = np.arange(n - 1)
    odo = np.zeros((n - 1, 2, n_cols))
    odo[t, 0, 2 * t], odo[t, 1, 2 * t + 1] = -1.0, -1.0
    odo[t, 0, 2 * t + 2], odo[t, 1, 2 * t + 3] = 1.0, 1.0
    jac[2 : 2 * n] = np.einsum("de,nek->ndk", w_odom, odo).reshape(-1, n_cols)
    res[2 : 2 * n] = ((dataset.odom - np.diff(traj, axis=0)) @ w_odom.T).reshape(-1)
    d = landmarks[dataset.landmark_idx] - traj[dataset.pose_idx]
    q = np.sum(d**2, axis=1)
    h = np.column_stack([np.arctan2(d[:, 1], d[:, 0]), np.sqrt(q)])
    block = np.stack(
        [np.column_stack([-d[:, 1] / q, d[:, 0] / q]), d / np.sqrt(q)[:, None]], axis=1
    )
    obs = np.zeros((n_obs, 2, n_cols))
    k = np.arange(n_obs)
    pc, lc = layout.pose_columns(dataset.pose_idx), layout.landmark_columns(dataset.landmark_idx)
    for axis in (0, 1):
        obs[k, :, pc + axis] = -block[:, :, axis]
        obs[k, :, lc + axis] = block[:, :, axis]
    r = dataset.measurements - h
    if wrap:
        r[:, 0] = _wrap(r[:, 0])
    w_landmark = sqrt_information(dataset.sigma_landmark)
    jac[2 * n :] = np.einsum("de,nek->ndk", w_landmark, obs).reshape(-1, n_cols)
    res[2 * n :] = (r @ w_landmark.T).reshape(-1)
    return jac, res


def _gauss_newton(dataset, wrap: bool):
    x = _initial_state(dataset)
    iteration = 0
    while iteration < GN_MAX_ITERATIONS:
        iteration += 1
        jac, res = _whitened_system(dataset, x, wrap)
        jac = scipy.sparse.csr_array(jac)  # sparse products: no BLAS threads on a busy box
        step = scipy.sparse.linalg.spsolve((jac.T @ jac).tocsc(), jac.T @ res)
        x = x + step
        if np.linalg.norm(step) < GN_STEP_TOLERANCE:
            break
    _, res = _whitened_system(dataset, x, wrap)
    return x, float(res @ res), iteration


@pytest.fixture(scope="module")
def bearing_range_dataset():
    return load(DATA_DIR / "sim_bearing_range.npz")


def test_bearing_range_dataset_has_unwrapped_bearings(bearing_range_dataset) -> None:
    d = bearing_range_dataset
    assert np.count_nonzero(d.measurements[:, 0] < -np.pi) >= 3
    # At the course's initial estimate some residuals straddle the ±π cut.
    traj, landmarks = d.layout.split(_initial_state(d))
    rel = landmarks[d.landmark_idx] - traj[d.pose_idx]
    raw = d.measurements[:, 0] - np.arctan2(rel[:, 1], rel[:, 0])
    assert np.count_nonzero(np.abs(raw) > np.pi) > 0


def test_bearing_range_dataset_gauss_newton_converges(bearing_range_dataset) -> None:
    d = bearing_range_dataset
    x, cost, iterations = _gauss_newton(d, wrap=True)
    dof = d.n_rows - d.n_cols
    assert iterations < GN_MAX_ITERATIONS, f"no convergence in {iterations} iterations"
    assert abs(cost - dof) < CHI2_SIGMAS * np.sqrt(2 * dof), f"cost {cost:.1f}, M - N = {dof}"
    traj, landmarks = d.layout.split(x)
    # Within a few bearing-range standard deviations (0.05 rad at ~3 m, 0.08 m).
    np.testing.assert_allclose(landmarks, d.gt_landmarks, atol=0.3)
    np.testing.assert_allclose(traj, d.gt_traj, atol=0.3)
    _, unwrapped_cost, _ = _gauss_newton(d, wrap=False)
    assert unwrapped_cost > 10 * cost, f"unwrapped {unwrapped_cost:.1f} vs wrapped {cost:.1f}"


# --------------------------------------------------------------------------------------
# Simulator properties
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["linear", "bearing_range"])
@pytest.mark.parametrize("trajectory", ["random_walk", "loop"])
def test_simulate_is_deterministic_and_seeded(model: str, trajectory: str) -> None:
    config = SimulationConfig(model=model, trajectory=trajectory, n_poses=200, seed=7)
    a, b = simulate(config), simulate(config)
    _assert_same_arrays(a.to_npz_dict(), b.to_npz_dict())
    c = simulate(dataclasses.replace(config, seed=8))
    assert not np.array_equal(a.odom, c.odom)
    assert a.name == config.name
    assert a.model == model


@pytest.mark.parametrize("min_range", [0.0, 0.4])
def test_observations_are_sorted_in_range_and_cover_every_landmark(min_range: float) -> None:
    config = SimulationConfig(
        n_poses=300, n_landmarks=60, sensor_radius=1.5, min_range=min_range, seed=4
    )
    d = simulate(config)
    key = d.pose_idx * d.n_landmarks + d.landmark_idx
    assert np.all(np.diff(key) > 0), "not sorted by (pose, landmark) or duplicated"
    distance = np.linalg.norm(_relative(d), axis=1)
    assert distance.max() <= config.sensor_radius
    assert distance.min() >= min_range
    np.testing.assert_array_equal(np.unique(d.landmark_idx), np.arange(d.n_landmarks))
    # Exactly the pairs in range (brute force).
    dist = np.linalg.norm(d.gt_landmarks[None] - d.gt_traj[:, None], axis=2)
    expected_pose, expected_landmark = np.nonzero(
        (dist >= min_range) & (dist <= config.sensor_radius)
    )
    np.testing.assert_array_equal(d.pose_idx, expected_pose)
    np.testing.assert_array_equal(d.landmark_idx, expected_landmark)


@pytest.mark.parametrize("min_range", [0.0, 0.5])
def test_max_observations_per_pose_keeps_the_nearest(min_range: float) -> None:
    cap = 2
    config = SimulationConfig(
        n_poses=120,
        n_landmarks=40,
        sensor_radius=2.5,
        min_range=min_range,
        max_observations_per_pose=cap,
        seed=5,
    )
    d = simulate(config)
    np.testing.assert_array_equal(np.unique(d.landmark_idx), np.arange(d.n_landmarks))
    distance = np.linalg.norm(_relative(d), axis=1)
    assert distance.max() <= config.sensor_radius
    assert distance.min() >= min_range
    dist = np.linalg.norm(d.gt_landmarks[None] - d.gt_traj[:, None], axis=2)
    visible = (dist >= min_range) & (dist <= config.sensor_radius)
    nearest = []  # brute force: each pose's `cap` nearest landmarks in range
    for i in range(d.n_poses):
        in_range = np.flatnonzero(visible[i])
        nearest.append(set(in_range[np.argsort(dist[i, in_range], kind="stable")][:cap].tolist()))
    capped = set().union(*nearest)
    extra = []
    for i in range(d.n_poses):
        kept = set(d.landmark_idx[d.pose_idx == i].tolist())
        assert nearest[i] <= kept, f"pose {i}: kept {kept}, nearest {nearest[i]}"
        extra += [(i, j) for j in kept - nearest[i]]
    # The only additions: landmarks the cap cut everywhere, once each, from their nearest pose.
    assert sorted(j for _, j in extra) == sorted(set(range(d.n_landmarks)) - capped)
    for i, j in extra:
        assert i == int(np.argmin(np.where(visible[:, j], dist[:, j], np.inf)))


def test_observed_pairs_rescues_capped_landmark_from_its_nearest_pose() -> None:
    trajectory = np.array([[0.0, 0.0], [1.0, 0.0]])
    landmarks = np.array([[0.1, 0.0], [1.1, 0.0], [0.6, 0.0]])
    pose_idx, landmark_idx = observed_pairs(trajectory, landmarks, 2.0, max_per_pose=1)
    np.testing.assert_array_equal(pose_idx, [0, 1, 1])
    np.testing.assert_array_equal(landmark_idx, [0, 1, 2])
    # Blind zone 0.2 m: both poses' nearest visible landmark is 2; landmark 0 is rescued by
    # pose 1 (0.9 m; pose 0 is 0.1 m away, too close) and landmark 1 by pose 0 (1.1 m).
    pose_idx, landmark_idx = observed_pairs(trajectory, landmarks, 2.0, 1, min_range=0.2)
    np.testing.assert_array_equal(pose_idx, [0, 0, 1, 1])
    np.testing.assert_array_equal(landmark_idx, [1, 2, 0, 2])


def test_observed_pairs_names_landmarks_nobody_sees() -> None:
    with pytest.raises(ValueError, match=r"landmarks \[1\] are not in range of any pose"):
        observed_pairs(np.zeros((2, 2)), np.array([[1.0, 0.0], [0.05, 0.0]]), 2.0, 1, 0.1)


def test_default_blind_zone_keeps_observations_away_from_the_robot() -> None:
    config = SimulationConfig(model="bearing_range", n_poses=400, n_landmarks=60, seed=9)
    d = simulate(config)
    distance = np.linalg.norm(_relative(d), axis=1)
    assert distance.min() >= config.min_range == 0.25
    assert np.all(d.measurements[:, 1] > 0)


@pytest.mark.parametrize(
    "sigma", [((0.04, 0.015), (0.015, 0.01)), ((0.01, -0.008), (-0.008, 0.02))]
)
def test_linear_noise_has_the_configured_covariance(sigma) -> None:
    config = SimulationConfig(
        n_poses=4000,
        n_landmarks=10,
        area=(3.0, 3.0),
        sensor_radius=10.0,
        sigma_odom=sigma,
        sigma_landmark=sigma,
        seed=11,
    )
    d = simulate(config)
    odom_noise = d.odom - np.diff(d.gt_traj, axis=0)
    landmark_noise = d.measurements - _relative(d)
    for noise in (odom_noise, landmark_noise):
        np.testing.assert_allclose(np.mean(noise, axis=0), 0.0, atol=5 * np.sqrt(0.04 / len(noise)))
        np.testing.assert_allclose(np.cov(noise.T), sigma, rtol=NOISE_SAMPLE_RTOL, atol=0.0)


def test_bearing_range_noise_and_unwrapped_bearings() -> None:
    sigma = ((0.0025, 0.0012), (0.0012, 0.0064))
    config = SimulationConfig(
        model="bearing_range",
        n_poses=2000,
        n_landmarks=12,
        area=(6.0, 6.0),
        sensor_radius=20.0,
        sigma_landmark=sigma,
        seed=12,
    )
    d = simulate(config)
    rel = _relative(d)
    true_bearing = np.arctan2(rel[:, 1], rel[:, 0])
    assert np.all((true_bearing > -np.pi) & (true_bearing <= np.pi))
    noise = d.measurements - np.column_stack([true_bearing, np.hypot(rel[:, 0], rel[:, 1])])
    # Bearings are not wrapped after adding noise: no 2π jumps, and some leave (-π, π].
    assert np.abs(noise[:, 0]).max() < 8 * np.sqrt(sigma[0][0])
    assert np.count_nonzero(d.measurements[:, 0] < -np.pi) > 0
    assert np.all(d.measurements[:, 1] > 0)
    np.testing.assert_allclose(np.cov(noise.T), sigma, rtol=NOISE_SAMPLE_RTOL, atol=0.0)


def test_random_walk_stays_in_area_with_configured_steps() -> None:
    config = SimulationConfig(n_poses=3000, area=(4.0, 3.0), step_length=0.2, seed=13)
    d = simulate(config)
    steps = np.linalg.norm(np.diff(d.gt_traj, axis=0), axis=1)
    assert np.all(steps <= config.step_length + 1e-12)
    assert np.median(steps) == pytest.approx(config.step_length, rel=1e-12)
    start = np.array(config.area) / 2.0  # the walk starts at the area's centre
    for points in (d.gt_traj, d.gt_landmarks):
        assert np.all(points + start >= -1e-12)
        assert np.all(points + start <= np.array(config.area) + 1e-12)


def test_loop_walks_an_ellipse_at_constant_speed() -> None:
    config = SimulationConfig(trajectory="loop", n_poses=400, area=(6.0, 4.0), step_length=0.1)
    d = simulate(config)
    steps = np.linalg.norm(np.diff(d.gt_traj, axis=0), axis=1)
    np.testing.assert_allclose(steps, config.step_length, rtol=1e-3)
    assert np.linalg.norm(d.gt_traj[50:], axis=1).min() < config.step_length


def test_simulate_handles_a_hundred_thousand_observations() -> None:
    config = SimulationConfig(
        n_poses=20_000, n_landmarks=4_000, area=(60.0, 60.0), step_length=0.5, sensor_radius=2.0
    )
    d = simulate(config)
    assert d.n_observations > 100_000


def test_tiny_dataset_helper() -> None:
    rng = np.random.default_rng(0)
    for model in ("linear", "bearing_range"):
        d = tiny_dataset(model, rng, n_poses=6, n_landmarks=3)
        assert (d.n_poses, d.n_landmarks, d.model) == (6, 3, model)
        assert d.sigma_odom[0, 1] != 0.0


# --------------------------------------------------------------------------------------
# Config validation
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"model": "nonlinear"}, "model must be one of"),
        ({"trajectory": "spiral"}, "trajectory must be one of"),
        ({"n_poses": 0}, "n_poses must be >= 1"),
        ({"n_landmarks": 2.5}, "n_landmarks must be an integer"),
        ({"seed": -1}, "seed must be >= 0"),
        ({"area": (10.0, -1.0)}, "area must be two positive numbers"),
        ({"step_length": 0.0}, "step_length must be positive"),
        ({"sensor_radius": float("nan")}, "sensor_radius must be positive"),
        ({"turn_sigma": -0.1}, "turn_sigma must be >= 0"),
        ({"min_range": -0.1}, "min_range must be >= 0 and below sensor_radius"),
        ({"min_range": 2.0}, "min_range must be >= 0 and below sensor_radius 2.0"),
        ({"max_observations_per_pose": 0}, "max_observations_per_pose"),
        ({"sigma_odom": (1.0, 2.0, 3.0)}, "sigma_odom must be 2x2"),
        ({"sigma_odom": ((1.0, 0.2), (0.3, 1.0))}, "sigma_odom is not symmetric"),
        ({"sigma_landmark": ((1.0, 2.0), (2.0, 1.0))}, "sigma_landmark is not positive definite"),
        ({"trajectory": "loop", "n_poses": 10}, "loop does not close"),
    ],
)
def test_config_rejects_bad_values(changes: dict, message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        SimulationConfig(**changes)


def test_config_normalizes_covariances_to_tuples() -> None:
    config = SimulationConfig(sigma_odom=np.array([0.04, 0.015, 0.015, 0.01]))
    assert config.sigma_odom == ((0.04, 0.015), (0.015, 0.01))
    assert hash(config) == hash(dataclasses.replace(config))


def test_unreachable_sensor_radius_is_an_error() -> None:
    config = SimulationConfig(n_poses=2, area=(1000.0, 1000.0), sensor_radius=0.01, min_range=0)
    with pytest.raises(ValueError, match="within sensor_radius"):
        simulate(config)


# --------------------------------------------------------------------------------------
# slam-xcheck simulate
# --------------------------------------------------------------------------------------


def test_cli_simulate_writes_a_loadable_file(tmp_path: Path, capsys) -> None:
    out = tmp_path / "walk.npz"
    argv = shlex.split(
        f"simulate {out} --model bearing_range --trajectory loop --poses 300 --landmarks 12 "
        "--seed 3 --radius 2.5 --sigma-odom 1e-4 2e-5 2e-5 4e-5 "
        "--sigma-landmark 0.0025 0.001 0.001 0.0049"
    )
    assert cli_main(argv) == 0
    printed = capsys.readouterr().out
    d = load(out)
    assert printed.startswith(d.summary())
    expected = simulate(
        SimulationConfig(
            model="bearing_range",
            trajectory="loop",
            n_poses=300,
            n_landmarks=12,
            seed=3,
            sensor_radius=2.5,
            sigma_odom=((1e-4, 2e-5), (2e-5, 4e-5)),
            sigma_landmark=((0.0025, 0.001), (0.001, 0.0049)),
        )
    )
    _assert_same_arrays(d.to_npz_dict(), expected.to_npz_dict())


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--sigma-odom", "1", "2", "3", "4"], "sigma_odom is not symmetric"),
        (["--trajectory", "loop", "--poses", "5"], "loop does not close"),
        (["--poses", "0"], "n_poses must be >= 1"),
    ],
)
def test_cli_simulate_bad_values_exit_2_with_one_line(
    tmp_path: Path, capsys, extra: list[str], message: str
) -> None:
    assert cli_main(["simulate", str(tmp_path / "x.npz"), *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert message in err
    assert "Traceback" not in err
    assert not (tmp_path / "x.npz").exists()


def test_cli_simulate_refuses_missing_folder_and_wrong_suffix(tmp_path: Path, capsys) -> None:
    assert cli_main(["simulate", str(tmp_path / "no" / "x.npz")]) == 2
    assert cli_main(["simulate", str(tmp_path / "x.txt")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert "does not exist" in err[0]
    assert "must end in .npz" in err[1]
