"""Every linear solver: against numpy's lstsq, by factorization identities, on course files."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.linalg
from conftest import course_path
from helpers import random_linear_dataset
from threadpoolctl import threadpool_limits

from native.course.linear_system import build_linear_system
from native.figures.summary import rmse
from native.schema.dataset import load
from native.solvers import cholmod, direct
from native.solvers import registry as solvers
from native.solvers.registry import (
    METHODS,
    ProblemTooLarge,
    SolverUnavailable,
    available_methods,
    solve,
)

LSTSQ_ATOL = 1e-9
"""Small random problems (cond(A^T A) ~1e4, |x| ~10 m): every method matches lstsq to ~1e-12;
1e-9 m is the issue's bound."""
IDENTITY_RTOL = 1e-10
"""Relative residual of a factorization identity (rounding of O(nnz) products, ~1e-14)."""

COURSE_STATE_ATOL = 1e-7
"""Largest difference between two methods' states on the course files [m]. Measured: 2e-8
(pinv vs lu_mmd on 2d_linear), <1e-8 for the sparse methods; almost all of it is the rigid
offset of the map, the gauge direction with cond(A^T A) ~9e7, whose forward-error bound
cond * eps * |x| (~50 m) is ~1e-6 m. 1e-7 sits between the two, and 5 orders of magnitude
below the estimation error (~2 cm)."""
COURSE_SHAPE_ATOL = 1e-8
"""Largest difference after removing each state's mean offset [m]. Measured 3.4e-9 (pinv),
<2e-12 for the sparse methods: the shape of the map is well conditioned."""
RMSE_BOUND_FACTOR = 2.0
"""RMSE against ground truth must stay below this factor times its expected value, see
`expected_rmse`. Measured ratios: 0.90 (2d_linear, 2d_linear_loop). The errors are strongly
correlated along the trajectory (odometry drift), so one file's RMSE fluctuates a lot around
its expectation; by Markov's inequality P(RMSE > 2 E[RMSE^2]^{1/2}) <= 1/4 in the worst case
and far less for Gaussian errors."""

MANUAL_LU_ATOL = 1e-10
"""Own substitutions vs SuperLU's on the same factors: rounding in a different order
(measured 2e-12 on |x| ~1 m)."""

ALL_AVAILABLE = available_methods()


def small_problem(seed: int) -> tuple[scipy.sparse.csr_array, np.ndarray]:
    dataset = random_linear_dataset(
        np.random.default_rng(seed), n_poses=8, n_landmarks=5, n_observations=24
    )
    return build_linear_system(dataset)


def skip_if_unavailable(method: str) -> None:
    if method not in ALL_AVAILABLE:
        pytest.skip(solvers.method_requirement(method) or f"{method} unavailable")


def assert_upper_triangular(factor: scipy.sparse.sparray) -> None:
    coo = scipy.sparse.coo_array(factor)
    below = coo.row > coo.col
    assert not np.any(coo.data[below]), f"{np.count_nonzero(coo.data[below])} entries below diag"


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_solver_matches_lstsq(method: str, seed: int) -> None:
    skip_if_unavailable(method)
    A, b = small_problem(seed)
    expected = np.linalg.lstsq(A.toarray(), b, rcond=None)[0]
    solution = solve(A, b, method)
    assert solution.x.shape == (A.shape[1],)
    np.testing.assert_allclose(solution.x, expected, rtol=0, atol=LSTSQ_ATOL)
    for phase, seconds in solution.timings.items():
        assert seconds >= 0.0, phase
    if solution.factor is not None:
        assert solution.factor_nnz == solution.factor.nnz
        assert solution.factor.shape == (A.shape[1], A.shape[1])


@pytest.mark.parametrize("method", ["lu", "lu_colamd", "lu_mmd", "lu_colamd_manual"])
def test_lu_identity(method: str) -> None:
    """``Pr (A^T A) Pc = L U``: L recovered from U and the permutations is unit lower."""
    A, b = small_problem(3)
    solution = solve(A, b, method)
    U = solution.factor.toarray()
    assert solution.factor_name == "U"
    assert_upper_triangular(solution.factor)
    AtA = (A.T @ A).toarray()
    perm_r = solution.row_permutation
    cols = (
        np.arange(A.shape[1])
        if solution.column_permutation is None
        else solution.column_permutation
    )
    permuted = AtA[np.argsort(perm_r)][:, cols]  # Pr (A^T A) Pc
    L = np.linalg.solve(U.T, permuted.T).T  # permuted U^{-1}
    np.testing.assert_allclose(np.triu(L, 1), 0.0, rtol=0, atol=IDENTITY_RTOL * np.abs(L).max())
    np.testing.assert_allclose(np.diag(L), 1.0, rtol=IDENTITY_RTOL)
    # And against SuperLU's own L for the same ordering.
    permc = {"lu": "NATURAL", "lu_mmd": "MMD_AT_PLUS_A"}.get(method, "COLAMD")
    lu = scipy.sparse.linalg.splu((A.T @ A).tocsc(), permc_spec=permc)
    np.testing.assert_allclose(L, lu.L.toarray(), rtol=0, atol=IDENTITY_RTOL * np.abs(L).max())
    np.testing.assert_allclose(
        (lu.L @ lu.U).toarray(), permuted, rtol=0, atol=IDENTITY_RTOL * np.abs(AtA).max()
    )


@pytest.mark.parametrize("method", ["qr", "qr_colamd"])
def test_qr_identity(method: str) -> None:
    """``R^T R = E^T (A^T A) E`` with E the returned column permutation, R upper triangular."""
    skip_if_unavailable(method)
    A, b = small_problem(4)
    solution = solve(A, b, method)
    assert solution.factor_name == "R"
    assert_upper_triangular(solution.factor)
    R = solution.factor.toarray()
    n = A.shape[1]
    E = np.arange(n) if solution.column_permutation is None else solution.column_permutation
    np.testing.assert_array_equal(np.sort(E), np.arange(n))
    AE = A.toarray()[:, E]
    np.testing.assert_allclose(
        R.T @ R, AE.T @ AE, rtol=0, atol=IDENTITY_RTOL * np.abs(AE.T @ AE).max()
    )
    if method == "qr":
        np.testing.assert_array_equal(E, np.arange(n))


def test_qr_colamd_permutes_columns() -> None:
    skip_if_unavailable("qr_colamd")
    A, b = small_problem(5)
    E = solve(A, b, "qr_colamd").column_permutation
    assert E is not None
    assert not np.array_equal(E, np.arange(A.shape[1])), "COLAMD kept the natural order"


def test_cholmod_identity() -> None:
    """``L L^T = (A^T A)[p][:, p]``."""
    skip_if_unavailable("cholmod")
    A, b = small_problem(6)
    solution = solve(A, b, "cholmod")
    assert solution.factor_name == "L"
    L = solution.factor.toarray()
    np.testing.assert_allclose(np.triu(L, 1), 0.0, rtol=0, atol=0)
    p = solution.column_permutation
    AtA = (A.T @ A).toarray()
    np.testing.assert_allclose(
        L @ L.T, AtA[p][:, p], rtol=0, atol=IDENTITY_RTOL * np.abs(AtA).max()
    )


def test_cholmod_symbolic_cache_reuses_one_pattern_only() -> None:
    """A `SymbolicCache` orders once per sparsity pattern; answers are unchanged."""
    skip_if_unavailable("cholmod")
    A, b = small_problem(7)
    cache = solvers.SymbolicCache()
    first = solve(A, b, "cholmod", reuse=cache)
    scaled = solve(2.0 * A, b, "cholmod", reuse=cache)  # same pattern, other values
    assert cache.hits == 1
    np.testing.assert_allclose(scaled.x, 0.5 * first.x, rtol=1e-12, atol=1e-12)
    fresh = solve(2.0 * A, b, "cholmod")
    np.testing.assert_allclose(scaled.x, fresh.x, rtol=0, atol=1e-12)
    other, b_other = small_problem(8)  # another pattern: a new analysis, not a stale one
    expected = np.linalg.lstsq(other.toarray(), b_other, rcond=None)[0]
    np.testing.assert_allclose(
        solve(other, b_other, "cholmod", reuse=cache).x, expected, rtol=0, atol=LSTSQ_ATOL
    )
    assert cache.hits == 1


def test_cholmod_orders_with_metis_on_large_problems(monkeypatch: pytest.MonkeyPatch) -> None:
    """Above `CHOLMOD_METIS_MIN_COLS` the ordering switches to METIS; the answer does not."""
    skip_if_unavailable("cholmod")
    A, b = small_problem(9)
    amd = solve(A, b, "cholmod")
    monkeypatch.setattr(cholmod, "CHOLMOD_METIS_MIN_COLS", 1)
    metis = solve(A, b, "cholmod")
    np.testing.assert_allclose(metis.x, amd.x, rtol=0, atol=LSTSQ_ATOL)


def test_manual_lu_equals_superlu_solve() -> None:
    for seed in range(3):
        A, b = small_problem(10 + seed)
        manual = solve(A, b, "lu_colamd_manual")
        reference = solve(A, b, "lu_colamd")
        np.testing.assert_allclose(manual.x, reference.x, rtol=0, atol=MANUAL_LU_ATOL)
        np.testing.assert_array_equal(manual.column_permutation, reference.column_permutation)
        assert manual.factor_nnz == reference.factor_nnz


def test_permuted_substitution_honours_row_pivoting() -> None:
    """A non-symmetric matrix makes SuperLU pivot rows (perm_r != perm_c)."""
    rng = np.random.default_rng(7)
    M = scipy.sparse.random_array((30, 30), density=0.2, rng=rng) + scipy.sparse.eye_array(30)
    M = scipy.sparse.csc_array(M)
    M[0, 0] = 1e-6  # force a pivot
    lu = scipy.sparse.linalg.splu(M, permc_spec="COLAMD")
    assert not np.array_equal(lu.perm_r, lu.perm_c)
    rhs = rng.normal(size=30)
    x = direct.permuted_lu_substitution(lu, rhs)
    np.testing.assert_allclose(M @ x, rhs, rtol=0, atol=1e-9)


def test_unknown_method_is_a_value_error() -> None:
    A, b = small_problem(0)
    with pytest.raises(ValueError, match="unknown solver 'cholesky'"):
        solve(A, b, "cholesky")


def test_mismatched_shapes_are_refused() -> None:
    A, b = small_problem(0)
    with pytest.raises(ValueError, match="expected"):
        solve(A, b[:-1], "lu")


def test_pinv_refuses_problem_that_does_not_fit(monkeypatch: pytest.MonkeyPatch) -> None:
    A, b = small_problem(0)
    monkeypatch.setattr(direct, "available_memory_bytes", lambda: 1000)
    with pytest.raises(ProblemTooLarge, match=r"dense 26 x 26 .* available"):
        solve(A, b, "pinv")


def test_pinv_estimate_for_a_large_problem() -> None:
    # 100k columns: 6 * 8 * 1e10 bytes = 480 GB, refused on any ordinary machine.
    assert direct.pinv_memory_bytes(100_000) == 480_000_000_000


def test_qr_without_sparseqr_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    A, b = small_problem(0)
    monkeypatch.setitem(sys.modules, "sparseqr", None)  # import now raises ImportError
    with pytest.raises(SolverUnavailable, match="pip install sparseqr") as info:
        solve(A, b, "qr_colamd")
    assert "\n" not in str(info.value)
    assert "qr" not in solvers.available_methods()
    assert "lu_colamd" in solvers.available_methods()


def test_cholmod_without_scikit_sparse(monkeypatch: pytest.MonkeyPatch) -> None:
    A, b = small_problem(0)
    monkeypatch.setitem(sys.modules, "sksparse.cholmod", None)
    with pytest.raises(SolverUnavailable, match="scikit-sparse"):
        solve(A, b, "cholmod")


# --------------------------------------------------------------------------------------
# Course files
# --------------------------------------------------------------------------------------


def expected_rmse(A: scipy.sparse.sparray, n_poses: int) -> tuple[float, float]:
    """Expected RMSE of poses and landmarks of the least-squares estimate.

    The estimate's error is Gaussian with covariance ``(A^T A)^{-1}`` if the noise model is
    right. The unit prior, though, is not a noisy measurement here: it puts pose 0 at the
    origin, where the ground truth has it, and the optimum satisfies it exactly (the other
    factors see differences only). So the error covariance is that of the other variables
    given pose 0: the inverse of ``A^T A`` without pose 0's rows and columns. Then
    ``E[sum of squared pose errors] = trace`` of its pose block, and the same for landmarks.
    """
    info = (A.T @ A).toarray()[2:, 2:]
    variances = np.diag(np.linalg.inv(info))
    n_pose_entries = 2 * (n_poses - 1)
    n_landmarks = (info.shape[0] - n_pose_entries) // 2
    return (
        float(np.sqrt(variances[:n_pose_entries].sum() / n_poses)),
        float(np.sqrt(variances[n_pose_entries:].sum() / n_landmarks)),
    )


@pytest.fixture(scope="module", params=["2d_linear", "2d_linear_loop"])
def course_system(request: pytest.FixtureRequest):
    dataset = load(course_path(request.param))
    A, b = build_linear_system(dataset)
    reference = solve(A, b, "lu_mmd").x
    return dataset, A, b, reference


@pytest.mark.parametrize("method", METHODS)
def test_course_methods_equal_each_other(course_system, method: str) -> None:
    skip_if_unavailable(method)
    dataset, A, b, reference = course_system
    # One BLAS thread: pinv's dense SVD (now eigh) with OpenBLAS's 2 threads on this 2-core
    # machine took 3.6x longer (2d_linear under load: 32 s vs 8.8 s).
    with threadpool_limits(limits=1):
        x = solve(A, b, method).x
    diff = (x - reference).reshape(-1, 2)
    print(f"{dataset.name} {method}: max |x - x_lu_mmd| = {np.abs(diff).max():.3g} m")
    np.testing.assert_allclose(x, reference, rtol=0, atol=COURSE_STATE_ATOL)
    np.testing.assert_allclose(diff - diff.mean(axis=0), 0.0, rtol=0, atol=COURSE_SHAPE_ATOL)


def test_course_rmse_within_noise_bound(course_system) -> None:
    dataset, A, _, reference = course_system
    trajectory, landmarks = dataset.layout.split(reference)
    pose_rmse, landmark_rmse = (
        rmse(trajectory, dataset.gt_traj),
        rmse(landmarks, dataset.gt_landmarks),
    )
    expected_pose, expected_landmark = expected_rmse(A, dataset.n_poses)
    print(
        f"{dataset.name}: RMSE poses {pose_rmse:.4f} m (expected {expected_pose:.4f}), "
        f"landmarks {landmark_rmse:.4f} m (expected {expected_landmark:.4f})"
    )
    assert pose_rmse < RMSE_BOUND_FACTOR * expected_pose
    assert landmark_rmse < RMSE_BOUND_FACTOR * expected_landmark
