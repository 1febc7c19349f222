"""The marginals rule (`compare.checks.marginals`, `compare.checks.solve_bounds`): blocks
judged relative to the covariance, ``||Σ_b^{-1/2} Σ_a Σ_b^{-1/2} - I||_2``, against bounds
derived from the rounding of a Cholesky of ``AᵀA``. Real native and GTSAM marginals pass on
course files and public pose graphs; a block scaled by 1 + 1e-3 fails; each row says what
its tolerance was derived from; the bounds hold against dense oracles."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse
from conftest import course_path
from public_data import data_path, spec

import compare.checks.pose_graph_depth as depth
import compare.checks.solve_bounds as solve_bounds
import slam_gtsam
from compare.checks.marginals import (
    block_relative_error,
    compare_marginals,
    native_against_gtsam,
    spaced_ids,
)
from compare.checks.solve_bounds import _perron, block_relative_bounds, conditioned
from native.course.linear_system import build_linear_system
from native.course.linearization import linearize
from native.io import read
from native.pose_graph.initialization import initial_values
from native.schema.dataset import load
from native.schema.results import MarginalBlocks
from native.solvers.gauss_newton import gauss_newton
from native.solvers.marginals import native_marginals


def test_block_relative_error_is_the_generalized_eigenvalue_change() -> None:
    rng = np.random.default_rng(1)
    M = rng.normal(size=(6, 3, 3))
    b = M @ np.swapaxes(M, 1, 2) + 0.1 * np.eye(3)
    N = rng.normal(scale=1e-3, size=(6, 3, 3))
    a = b + 0.5 * (N + np.swapaxes(N, 1, 2))
    got = block_relative_error(a, b)
    expected = [
        np.abs(scipy.linalg.eigh(a[k], b[k], eigvals_only=True) - 1).max() for k in range(6)
    ]
    np.testing.assert_allclose(got, expected, rtol=1e-9)
    np.testing.assert_allclose(block_relative_error(b * (1 + 1e-3), b), 1e-3, rtol=1e-9)
    assert np.all(block_relative_error(b, b) < 1e-14)


def test_block_relative_error_edge_cases() -> None:
    zero = np.zeros((1, 3, 3))
    assert block_relative_error(zero, zero)[0] == 0.0  # a fixed variable: no covariance
    assert np.isnan(block_relative_error(np.eye(2)[None], -np.eye(2)[None]))[0]
    assert np.isnan(block_relative_error(np.full((1, 2, 2), np.nan), np.eye(2)[None]))[0]
    assert block_relative_error(np.zeros((0, 2, 2)), np.zeros((0, 2, 2))).shape == (0,)


def _system(name: str):  # type: ignore[no-untyped-def]
    dataset = load(course_path(name))
    if dataset.model == "linear":
        A, _ = build_linear_system(dataset)
        state = slam_gtsam.solve(dataset).state
    else:
        state = gauss_newton(dataset, method="qr_colamd").state
        A, _ = linearize(dataset, state)
    return dataset, scipy.sparse.csr_array(A), state


@pytest.mark.parametrize("name", ["2d_nonlinear", "2d_linear_loop"])
def test_course_marginals_pass_and_a_scaled_block_fails(name: str) -> None:
    dataset, A, state = _system(name)
    pi, li = spaced_ids(dataset.n_poses, 10), spaced_ids(dataset.n_landmarks, 10)
    native = native_marginals(A, dataset.layout, pi, li)
    gtsam = slam_gtsam.marginals(dataset, state, pi, li)
    check = compare_marginals(native, gtsam, system=A, layout=dataset.layout)
    print(check.pretty_str())
    assert check.passed, check.pretty_str()
    for row in check.criteria:
        assert 0 < row.tolerance < 1e-3, row
        assert "componentwise rounding bound" in row.detail
        assert "scaled cond" in row.detail

    landmarks = native.landmarks.copy()
    landmarks[2] *= 1.0 + 1e-3
    broken = MarginalBlocks(native.pose_ids, native.poses, native.landmark_ids, landmarks)
    check = compare_marginals(broken, gtsam, system=A, layout=dataset.layout)
    assert not check.passed
    assert [(m.kind, m.index) for m in check.mismatches] == [("landmark", int(li[2]))]
    np.testing.assert_allclose(check.mismatches[0].relative_error, 1e-3, rtol=1e-3)


def test_native_against_gtsam_at_one_point() -> None:
    dataset, _, _ = _system("2d_nonlinear")
    config = slam_gtsam.GtsamConfig(optimizer="gn")
    native = gauss_newton(dataset, method="lu_colamd")
    gtsam = slam_gtsam.solve(dataset, config)
    skipped: list[str] = []

    def graph(**kw):  # type: ignore[no-untyped-def]
        return slam_gtsam.build_graph(dataset, config.prior, **kw)

    check = native_against_gtsam(
        dataset, native, None, linearize, gtsam, config, 8, None, skipped, graph
    )
    assert check is not None
    assert not skipped
    print(check.pretty_str())
    assert check.passed, check.pretty_str()
    assert "heading hold" in check.criteria[0].detail


def test_compare_marginals_needs_a_source_for_its_tolerance() -> None:
    dataset, A, _ = _system("2d_linear_loop")
    blocks = native_marginals(A, dataset.layout, [0, 1], [0])
    with pytest.raises(ValueError, match="needed for a tolerance"):
        compare_marginals(blocks, blocks)
    normwise = compare_marginals(blocks, blocks, system=A)
    assert "2 mu" in normwise.criteria[0].detail
    given = compare_marginals(blocks, blocks, limits=(np.full(2, 1e-9), np.full(1, 1e-9)))
    assert given.passed
    assert given.criteria[0].tolerance == 1e-9


def test_bounds_hold_against_a_dense_inverse() -> None:
    _dataset, A, _ = _system("2d_linear_loop")
    c = conditioned(A)
    H = c.H.toarray()
    dense_w = np.linalg.eigvalsh(np.diag(c.d_inv) @ H @ np.diag(c.d_inv))
    np.testing.assert_allclose(c.bound.lambda_max, dense_w[-1], rtol=3e-3)
    np.testing.assert_allclose(c.bound.lambda_min, dense_w[0], rtol=3e-3)
    covariance = np.linalg.inv(H)
    blocks = [np.arange(2 * i, 2 * i + 2) for i in (0, 7, 50)]
    rounding, jac = block_relative_bounds(c, blocks)
    assert np.all(jac == 0.0)
    assert np.all(rounding <= c.bound.relative * (1 + 1e-12))  # componentwise <= normwise
    sparse = c.solve(np.eye(H.shape[0])[:, np.concatenate(blocks)])
    for k, idx in enumerate(blocks):
        ours = sparse[idx, 2 * k : 2 * k + 2]
        error = block_relative_error(ours[None], covariance[np.ix_(idx, idx)][None])[0]
        print(f"block {k}: {error:.2e} <= {2 * rounding[k]:.2e}")
        assert error <= 2 * rounding[k]  # both computations' rounding


def test_perron_bound_is_an_upper_bound() -> None:
    rng = np.random.default_rng(2)
    M = np.abs(rng.normal(size=(30, 30)))
    M = M + M.T + np.diag(np.full(30, 3.0))
    top = float(np.linalg.eigvalsh(M)[-1])
    bound = _perron(lambda v: M @ v, 30)
    assert top <= bound <= top * 1.01


@pytest.mark.parametrize("direct", [256, 3, 0])
def test_covariance_norm_bound_covers_every_sign_pattern(direct: int, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(solve_bounds, "DIRECT_COLUMNS", direct)
    rng = np.random.default_rng(4)
    A = scipy.sparse.random(40, 10, density=0.4, random_state=5) + scipy.sparse.eye(40, 10)
    c = conditioned(scipy.sparse.csr_array(A))
    w = rng.uniform(0, 1, 10)
    covariance = np.linalg.inv(c.H.toarray())
    signs = np.array(np.meshgrid(*[[-1, 1]] * 10)).reshape(10, -1).T  # every vertex of |v| <= w
    worst = max(float(np.sqrt((s * w) @ covariance @ (s * w))) for s in signs)
    bound = c.covariance_norm_bound(w)
    print(f"direct {direct}: max {worst:.4g} <= bound {bound:.4g}")
    assert worst <= bound * (1 + 1e-12)


@pytest.fixture(scope="module", params=("intel-sesync.g2o", "simulation-pose-landmark.g2o"))
def pose_graph_run(request):  # type: ignore[no-untyped-def]
    fmt, ignore, _ = spec(request.param)
    graph = read(data_path(request.param), fmt, ignore_tags=ignore)
    start = initial_values(graph)
    side = depth.native_pose_graph_side(graph, start)
    return graph, side, side.solve("cholmod", start)


def test_pose_graph_marginals_pass(pose_graph_run) -> None:  # type: ignore[no-untyped-def]
    graph, side, run = pose_graph_run
    figures, blocks = depth.marginal_figures(graph, run, side, 10)
    for f in figures:
        print(f"{graph.name} {f.name}: {f.value:.2e} <= {f.tolerance:.2e}; {f.detail}")
        assert f.passed, f.detail
        assert 0 < f.tolerance < 1e-3
        assert "LogmapDerivative" in f.detail
        assert "scaled cond" in f.detail
    assert blocks["native_poses"].shape == (10, 3, 3)


def test_pose_graph_scaled_covariance_fails(pose_graph_run, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    graph, side, run = pose_graph_run
    real = depth.native_marginals

    def scaled(*args):  # type: ignore[no-untyped-def]
        poses, landmarks = real(*args)
        return poses * (1 + 1e-3), landmarks * (1 + 1e-3)

    monkeypatch.setattr(depth, "native_marginals", scaled)
    figures, _ = depth.marginal_figures(graph, run, side, 10)
    assert figures
    assert not any(f.passed for f in figures)
    assert all(abs(f.value - 1e-3) < 1e-6 or f.value > 1e-3 for f in figures)
