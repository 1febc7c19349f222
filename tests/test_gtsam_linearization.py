"""slam_gtsam's linearization exports and cost against an independent numpy oracle.

The oracle below is written from the course's formulas, with the symmetric
``Σ^{-1/2}`` whitening, and shares no code with `native` or `slam_gtsam`. GTSAM whitens
with a Cholesky factor instead, so rows are compared only where Σ is diagonal (the course
files); with a full Σ the comparison is through ``AᵢᵀAᵢ`` and ``Aᵢᵀbᵢ``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import scipy.sparse
from conftest import course_path
from helpers import random_linear_dataset, tiny_dataset

from native.schema.dataset import Dataset, from_arrays, load
from slam_gtsam import (
    bearing_range,
    build_graph,
    course_cost,
    initial_state,
    linear_system,
    linearize_factors,
    solve,
    values_from_state,
)

NORMAL_RTOL = 1e-10
"""Relative agreement of ``AᵀA``/``Aᵀb`` entries (scaled by the largest entry): both sides
are a handful of flops per entry from the same inputs, so they agree to ~1e-14; 1e-10
leaves room for the Cholesky-versus-eigendecomposition square roots of Σ."""

ROW_ATOL_SCALE = 1e-12
"""Rows with diagonal Σ: absolute agreement relative to the largest whitened entry; GTSAM
drops ``|entry| <= 1e-12`` from ``sparseJacobian_`` and rounds at ~1e-16 relative."""

FD_STEP = 1e-6
"""Central-difference step relative to the range [m]: truncation ~step², rounding
~1e-16/step, both below `FD_RTOL`."""

FD_RTOL = 1e-7
"""Jacobians vs central differences, relative to the Jacobian's largest entry."""


# --------------------------------------------------------------------------------------
# Independent oracle (course formulas, symmetric whitening)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Oracle:
    """The course's linearization at a point, factor by factor, in measurement order."""

    kind: np.ndarray
    pose_id: np.ndarray
    other_id: np.ndarray
    columns: np.ndarray
    """(n, 4), -1 unused."""
    jacobian: np.ndarray
    """Unwhitened H, (n, 2, 4)."""
    residual: np.ndarray
    """z - h(x), bearing wrapped, (n, 2)."""
    covariance: np.ndarray
    """Σ of each factor, (n, 2, 2)."""

    def whitened(self) -> tuple[np.ndarray, np.ndarray]:
        """Symmetric-root whitened blocks and rhs."""
        w = np.array([_sym_inv_sqrt(s) for s in self.covariance])
        a = np.einsum("nij,njk->nik", w, self.jacobian)
        return a, np.einsum("nij,nj->ni", w, self.residual)

    def normal(self) -> tuple[np.ndarray, np.ndarray]:
        """AᵢᵀAᵢ and Aᵢᵀbᵢ."""
        a, b = self.whitened()
        return np.einsum("nri,nrj->nij", a, a), np.einsum("nri,nr->ni", a, b)

    def system(self, n_cols: int) -> tuple[scipy.sparse.csr_array, np.ndarray]:
        """The assembled whitened system (M, N), b (M,)."""
        a, b = self.whitened()
        n = a.shape[0]
        rows = np.repeat(2 * np.arange(n)[:, None] + np.arange(2)[None, :], 4, axis=1)
        cols = np.tile(self.columns, (1, 2))
        vals = a.reshape(n, 8)
        keep = cols >= 0
        mat = scipy.sparse.coo_array((vals[keep], (rows[keep], cols[keep])), shape=(2 * n, n_cols))
        return mat.tocsr(), b.reshape(-1)


def _sym_inv_sqrt(sigma: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eigh(sigma)
    return (v / np.sqrt(w)) @ v.T


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def oracle(dataset: Dataset, x: np.ndarray, prior_cov: np.ndarray | None = None) -> Oracle:
    n_poses, n_odom, n_obs = dataset.n_poses, dataset.n_odometry, dataset.n_observations
    r = x[: 2 * n_poses].reshape(-1, 2)
    lm = x[2 * n_poses :].reshape(-1, 2)
    n = 1 + n_odom + n_obs
    jac = np.zeros((n, 2, 4))
    res = np.zeros((n, 2))
    cov = np.zeros((n, 2, 2))
    cols = np.full((n, 4), -1)
    # prior: h = r0, z = 0
    jac[0, :, :2] = np.eye(2)
    res[0] = -r[0]
    cov[0] = np.eye(2) if prior_cov is None else prior_cov
    cols[0, :2] = [0, 1]
    # odometry: h = r_{t+1} - r_t
    t = np.arange(n_odom)
    o = slice(1, 1 + n_odom)
    jac[o, :, :2] = -np.eye(2)
    jac[o, :, 2:] = np.eye(2)
    res[o] = dataset.odom - (r[t + 1] - r[t])
    cov[o] = dataset.sigma_odom
    cols[o] = np.column_stack([2 * t, 2 * t + 1, 2 * t + 2, 2 * t + 3])
    # observations
    i, j = dataset.pose_idx, dataset.landmark_idx
    s = slice(1 + n_odom, n)
    d = lm[j] - r[i]
    if dataset.model == "linear":
        jac[s, :, :2] = -np.eye(2)
        jac[s, :, 2:] = np.eye(2)
        res[s] = dataset.measurements - d
    else:
        q = np.sum(d**2, axis=1)
        rho = np.sqrt(q)
        dx, dy = d[:, 0], d[:, 1]
        jac[s, 0] = np.column_stack([dy / q, -dx / q, -dy / q, dx / q])
        jac[s, 1] = np.column_stack([-dx / rho, -dy / rho, dx / rho, dy / rho])
        res[s, 0] = _wrap(dataset.measurements[:, 0] - np.arctan2(dy, dx))
        res[s, 1] = dataset.measurements[:, 1] - rho
    cov[s] = dataset.sigma_landmark
    lcol = 2 * n_poses + 2 * j
    cols[s] = np.column_stack([2 * i, 2 * i + 1, lcol, lcol + 1])
    kind = np.array(["prior"] + ["odometry"] * n_odom + ["landmark"] * n_obs)
    pose_id = np.concatenate([[0], t, i])
    other_id = np.concatenate([[-1], t + 1, j])
    return Oracle(kind, pose_id, other_id, cols, jac, res, cov)


def _probe_states(dataset: Dataset, rng: np.random.Generator) -> list[np.ndarray]:
    """The ground truth, the default start, and a far-off random state."""
    return [
        dataset.gt_state,
        initial_state(dataset),
        dataset.gt_state + rng.normal(0.0, 0.5, size=dataset.n_cols),
    ]


def _assert_normal_equal(actual, expected, what: str) -> None:
    scale = max(np.abs(expected).max(), 1.0)
    np.testing.assert_allclose(actual, expected, rtol=0, atol=NORMAL_RTOL * scale, err_msg=what)


# --------------------------------------------------------------------------------------
# linearize_factors
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["linear", "bearing_range"])
@pytest.mark.parametrize("prior", ["unit", "odom"])
def test_factor_blocks_match_oracle_with_full_covariance(model, prior):
    rng = np.random.default_rng(31)
    dataset = tiny_dataset(model, rng, n_poses=10, n_landmarks=5, full_cov=True)
    assert abs(dataset.sigma_landmark[0, 1]) > 0.0, "the case must have a correlated Σ"
    prior_cov = np.eye(2) if prior == "unit" else dataset.sigma_odom
    for x in _probe_states(dataset, rng):
        blocks = linearize_factors(dataset, x, prior=prior)
        ref = oracle(dataset, x, prior_cov)
        np.testing.assert_array_equal(blocks.kind, ref.kind)
        np.testing.assert_array_equal(blocks.pose_id, ref.pose_id)
        np.testing.assert_array_equal(blocks.other_id, ref.other_id)
        np.testing.assert_array_equal(blocks.columns, ref.columns)
        info, info_vec = blocks.normal_blocks()
        ref_info, ref_vec = ref.normal()
        _assert_normal_equal(info, ref_info, "AᵢᵀAᵢ")
        _assert_normal_equal(info_vec, ref_vec, "Aᵢᵀbᵢ")


def test_factor_blocks_are_cholesky_whitened():
    """GTSAM's W is the upper-triangular R with RᵀR = Σ⁻¹ (not the symmetric root)."""
    rng = np.random.default_rng(32)
    dataset = random_linear_dataset(rng, n_poses=5, n_landmarks=3, n_observations=8)
    x = rng.normal(size=dataset.n_cols)
    blocks = linearize_factors(dataset, x)
    ref = oracle(dataset, x)
    chol = np.array([np.linalg.cholesky(np.linalg.inv(s)).T for s in ref.covariance])
    expected_a = np.einsum("nij,njk->nik", chol, ref.jacobian)
    expected_b = np.einsum("nij,nj->ni", chol, ref.residual)
    np.testing.assert_allclose(blocks.jacobians, expected_a, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(blocks.rhs, expected_b, rtol=1e-12, atol=1e-12)
    assert not np.allclose(blocks.jacobians, ref.whitened()[0]), "rows differ for a full Σ"


def test_rhs_sign_is_z_minus_h():
    """b = W (z - h(x)), written out by hand for a two-pose, one-landmark problem."""
    dataset = from_arrays(
        {
            "gt_traj": np.zeros((2, 2)),
            "gt_landmarks": np.array([[1.0, 2.0]]),
            "odom": np.array([[0.5, 0.0]]),
            "observations": np.array([[1.0, 0.0, 0.7, 2.1]]),
            "sigma_odom": np.diag([0.04, 0.01]),
            "sigma_landmark": np.diag([0.25, 0.16]),
        },
        "linear",
        name="tiny_linear",
    )
    x = np.array([0.0, 0.0, 0.4, 0.1, 1.0, 2.0])
    b = linearize_factors(dataset, x).rhs
    np.testing.assert_allclose(b[1], [(0.5 - 0.4) / 0.2, (0.0 - 0.1) / 0.1], rtol=1e-14)
    np.testing.assert_allclose(b[2], [(0.7 - 0.6) / 0.5, (2.1 - 1.9) / 0.4], rtol=1e-12)


def test_bearing_residual_is_wrapped_across_pi():
    # Predicted bearing just below +π, measured bearings written as just above -π and as
    # below -π (the course files contain such unwrapped values).
    delta = 1e-3
    predicted = np.pi - delta
    measured = np.array([-np.pi + delta, -np.pi - 2 * np.pi + 2 * delta])
    dataset = from_arrays(
        {
            "gt_traj": np.zeros((1, 2)),
            "gt_landmarks": np.array([[np.cos(predicted), np.sin(predicted)]]),
            "odom": np.zeros((0, 2)),
            "observations": np.column_stack([[0.0, 0.0], [0.0, 0.0], measured, [1.0, 1.0]]),
            "sigma_odom": np.eye(2) * 1e-4,
            "sigma_landmark": np.diag([0.01**2, 0.1**2]),
        },
        "bearing_range",
        name="wrap_nonlinear",
    )
    blocks = linearize_factors(dataset, dataset.gt_state)
    np.testing.assert_allclose(blocks.rhs[1:, 0], [2 * delta / 0.01, 3 * delta / 0.01], rtol=1e-9)
    cost = course_cost(dataset, build_graph(dataset).graph, dataset.gt_state)
    np.testing.assert_allclose(cost, (2 * delta / 0.01) ** 2 + (3 * delta / 0.01) ** 2, rtol=1e-9)


@pytest.mark.parametrize("model", ["linear", "bearing_range"])
def test_bulk_factor_blocks_equal_each_jacobian_factor(model):
    """`linearize_factors` reads ``sparseJacobian_`` in bulk: the same blocks, bit for bit
    (no arithmetic in between), as each `JacobianFactor`'s own ``jacobian()``, b included
    where it is below ``sparseJacobian_``'s 1e-12 cut (the prior at its mean, exact odometry)."""
    rng = np.random.default_rng(36)
    dataset = tiny_dataset(model, rng, n_poses=9, n_landmarks=4, full_cov=True)
    x = initial_state(dataset)  # chained odometry: odometry residuals are ~0
    fg = build_graph(dataset)
    blocks = linearize_factors(dataset, x, graph=fg)
    linear = fg.graph.linearize(values_from_state(dataset, x))
    pose_dim = 3 if model == "bearing_range" else 2
    for k in range(blocks.n_factors):
        factor = linear.at(k)
        a, b = factor.jacobian()
        keys = list(factor.keys())
        np.testing.assert_array_equal(blocks.rhs[k], b[:2], err_msg=f"factor {k}")
        expected = np.zeros((2, 4))
        expected[:, :2] = a[:2, :2]
        if len(keys) == 2:
            second = pose_dim if keys[0] < dataset.n_poses else 2
            expected[:, 2:] = a[:2, second : second + 2]
        expected[np.abs(expected) <= 1e-12] = 0.0
        np.testing.assert_array_equal(blocks.jacobians[k], expected, err_msg=f"factor {k}")
    assert np.any(np.abs(blocks.rhs[1 : dataset.n_poses]) < 1e-12), "an exact residual is read"


# --------------------------------------------------------------------------------------
# linear_system
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["linear", "bearing_range"])
def test_linear_system_normal_equations_match_oracle(model):
    rng = np.random.default_rng(34)
    dataset = tiny_dataset(model, rng, n_poses=12, n_landmarks=6, full_cov=True)
    for x in _probe_states(dataset, rng):
        a, b = linear_system(dataset, x, prior="odom")
        assert isinstance(a, scipy.sparse.csr_array)
        assert a.shape == (dataset.n_rows, dataset.n_cols)
        ref_a, ref_b = oracle(dataset, x, dataset.sigma_odom).system(dataset.n_cols)
        _assert_normal_equal((a.T @ a).toarray(), (ref_a.T @ ref_a).toarray(), "AᵀA")
        _assert_normal_equal(a.T @ b, ref_a.T @ ref_b, "Aᵀb")


def test_linear_system_rows_equal_factor_blocks():
    rng = np.random.default_rng(35)
    dataset = tiny_dataset("bearing_range", rng, n_poses=12, n_landmarks=6)
    x = initial_state(dataset)
    a, b = linear_system(dataset, x)
    blocks = linearize_factors(dataset, x)
    n = blocks.n_factors
    rows = np.repeat(2 * np.arange(n)[:, None] + np.arange(2)[None, :], 4, axis=1)
    cols = np.tile(blocks.columns, (1, 2))
    keep = cols >= 0
    scattered = scipy.sparse.coo_array(
        (blocks.jacobians.reshape(n, 8)[keep], (rows[keep], cols[keep])), shape=a.shape
    ).toarray()
    scale = np.abs(scattered).max()
    np.testing.assert_allclose(a.toarray(), scattered, rtol=0, atol=ROW_ATOL_SCALE * scale)
    np.testing.assert_allclose(b, blocks.rhs.reshape(-1), rtol=0, atol=ROW_ATOL_SCALE * scale)


def test_course_file_rows_match_oracle(course_file):
    """Course covariances are diagonal: GTSAM's rows equal the course's rows exactly."""
    dataset = load(course_file)
    x = initial_state(dataset)
    ref = oracle(dataset, x)
    assert all(np.count_nonzero(s - np.diag(np.diag(s))) == 0 for s in ref.covariance[:2])
    ref_a, ref_b = ref.system(dataset.n_cols)
    a, b = linear_system(dataset, x)
    scale = abs(ref_a).max()
    assert abs(a - ref_a).max() <= ROW_ATOL_SCALE * scale
    b_scale = max(scale, np.abs(ref_b).max())
    np.testing.assert_allclose(b, ref_b, rtol=0, atol=ROW_ATOL_SCALE * b_scale)
    assert a.nnz == np.count_nonzero(ref_a.data)


def test_2d_linear_factor_blocks_match_oracle():
    dataset = load(course_path("2d_linear"))
    x = initial_state(dataset)
    blocks = linearize_factors(dataset, x)
    ref_a, ref_b = oracle(dataset, x).whitened()
    np.testing.assert_allclose(blocks.jacobians, ref_a, rtol=0, atol=1e-12 * np.abs(ref_a).max())
    np.testing.assert_allclose(blocks.rhs, ref_b, rtol=0, atol=1e-12 * np.abs(ref_a).max())


# --------------------------------------------------------------------------------------
# bearing_range
# --------------------------------------------------------------------------------------


def _bearing_range_probes(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    poses = rng.uniform(-5, 5, size=(40, 2))
    offsets = rng.normal(size=(40, 2)) * 3
    # bearings at ±π (landmark straight behind) and just either side, and short ranges
    offsets[:4] = [[-2.0, 1e-9], [-2.0, -1e-9], [-1.0, 1e-4], [-1.0, -1e-4]]
    offsets[4:8] *= 1e-3 / np.linalg.norm(offsets[4:8], axis=1, keepdims=True)
    return poses, poses + offsets


def test_bearing_range_matches_closed_form():
    poses, landmarks = _bearing_range_probes(np.random.default_rng(36))
    z, jac = bearing_range(poses, landmarks)
    d = landmarks - poses
    np.testing.assert_allclose(z[:, 1], np.hypot(d[:, 0], d[:, 1]), rtol=1e-14)
    np.testing.assert_allclose(_wrap(z[:, 0] - np.arctan2(d[:, 1], d[:, 0])), 0.0, atol=1e-14)
    assert np.all((z[:, 0] > -np.pi) & (z[:, 0] <= np.pi))
    q = np.sum(d**2, axis=1)
    expected = np.stack(
        [
            np.column_stack([d[:, 1] / q, -d[:, 0] / q, -d[:, 1] / q, d[:, 0] / q]),
            np.column_stack([-d[:, 0], -d[:, 1], d[:, 0], d[:, 1]]) / np.sqrt(q)[:, None],
        ],
        axis=1,
    )
    np.testing.assert_allclose(jac, expected, rtol=1e-12, atol=0)


def test_bearing_range_jacobian_matches_central_differences():
    poses, landmarks = _bearing_range_probes(np.random.default_rng(37))
    _, jac = bearing_range(poses, landmarks)
    state = np.hstack([poses, landmarks])
    step = FD_STEP * np.linalg.norm(landmarks - poses, axis=1)
    numeric = np.empty_like(jac)
    for c in range(4):
        e = np.zeros(4)
        e[c] = 1.0
        plus = state + step[:, None] * e
        minus = state - step[:, None] * e
        zp, _ = bearing_range(plus[:, :2], plus[:, 2:])
        zm, _ = bearing_range(minus[:, :2], minus[:, 2:])
        diff = zp - zm
        diff[:, 0] = _wrap(diff[:, 0])
        numeric[:, :, c] = diff / (2 * step[:, None])
    scale = np.abs(jac).max(axis=(1, 2), keepdims=True)
    np.testing.assert_allclose(jac / scale, numeric / scale, rtol=0, atol=FD_RTOL)


def test_bearing_range_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="shape"):
        bearing_range(np.zeros((3, 2)), np.zeros((2, 2)))


# --------------------------------------------------------------------------------------
# Cost: 2 · graph.error = Σ‖Σ^{-1/2} r‖²
# --------------------------------------------------------------------------------------


def _oracle_cost(dataset: Dataset, x: np.ndarray, prior_cov: np.ndarray | None = None) -> float:
    _, b = oracle(dataset, x, prior_cov).whitened()
    return float(np.sum(b**2))


@pytest.mark.parametrize("model", ["linear", "bearing_range"])
def test_twice_graph_error_is_whitened_residual_norm_full_covariance(model):
    rng = np.random.default_rng(38)
    dataset = tiny_dataset(model, rng, n_poses=15, n_landmarks=6, full_cov=True)
    for prior, prior_cov in (("unit", np.eye(2)), ("odom", dataset.sigma_odom)):
        graph = build_graph(dataset, prior).graph
        for x in _probe_states(dataset, rng):
            expected = _oracle_cost(dataset, x, prior_cov)
            np.testing.assert_allclose(course_cost(dataset, graph, x), expected, rtol=1e-12)


def test_solve_cost_is_whitened_residual_norm_at_the_estimate(course_file):
    dataset = load(course_file)
    result = solve(dataset)
    np.testing.assert_allclose(result.cost, _oracle_cost(dataset, result.state), rtol=1e-12)
