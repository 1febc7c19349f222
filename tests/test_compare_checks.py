"""Unit tests of compare's deeper checks (linearization, iterations, marginals) and of
`run_matrix`'s bookkeeping, on tiny simulated datasets. Each check is shown to pass on
unmodified inputs and to fail, pointing at the right place, on a deliberately broken one.

Backend-vs-backend agreement on real datasets is in ``tests/test_agreement_*.py``; no test
name here contains the word ``pytest -k`` selects those by."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.sparse
from helpers import tiny_dataset

import compare.checks.matrix
import slam_gtsam
from compare import (
    compare_iterations,
    compare_linearization,
    compare_marginals,
    native_marginals,
    run_matrix,
)
from compare.checks.matrix import spaced_ids
from native.course.initialization import initial_state
from native.course.linear_system import build_linear_system
from native.course.linearization import linearize
from native.schema.results import MarginalBlocks
from native.solvers.gauss_newton import gauss_newton

ORACLE_ATOL = 1e-10
"""[m²] A dense inverse of a ~40×40 AᵀA vs sparse per-block solves: rounding only. Absolute
because every block is ~1 m² (the unit prior's gauge variance) while off-diagonal entries
can be ~1e-13 m², where a relative test would only compare two rounding errors."""


@pytest.fixture(scope="module")
def bearing():
    """A small bearing-range dataset with correlated covariances, and its start point."""
    dataset = tiny_dataset("bearing_range", np.random.default_rng(21), n_poses=10, n_landmarks=5)
    return dataset, initial_state(dataset)


@pytest.fixture(scope="module")
def linear():
    return tiny_dataset("linear", np.random.default_rng(22), n_poses=12, n_landmarks=5)


def _modified(A: scipy.sparse.sparray, change) -> scipy.sparse.csr_array:
    """A copy of A with ``change(rows, cols, vals)`` applied to its COO triplets."""
    coo = scipy.sparse.coo_array(A)
    rows, cols, vals = coo.row.copy(), coo.col.copy(), coo.data.copy()
    change(rows, cols, vals)
    return scipy.sparse.coo_array((vals, (rows, cols)), shape=A.shape).tocsr()


def _observation_row(dataset, k: int) -> int:
    return 2 * dataset.n_poses + 2 * k


# --------------------------------------------------------------------------------------
# Linearization
# --------------------------------------------------------------------------------------


def test_linearization_check_passes_on_both_models(bearing, linear):
    dataset, x0 = bearing
    A, b = linearize(dataset, x0)
    check = compare_linearization(A, b, slam_gtsam.linearize_factors(dataset, x0))
    assert check.passed, check.pretty_str()
    A, b = build_linear_system(linear)
    check = compare_linearization(
        A, b, slam_gtsam.linearize_factors(linear, np.zeros(linear.n_cols))
    )
    assert check.passed, check.pretty_str()
    assert check.n_mismatched == 0


def test_linearization_sign_error_names_the_observation(bearing):
    dataset, x0 = bearing
    A, b = linearize(dataset, x0)
    k = 7
    row = _observation_row(dataset, k)
    landmark_col = dataset.layout.landmark_columns(dataset.landmark_idx[k])

    def flip(rows, cols, vals):
        (hit,) = np.flatnonzero((rows == row) & (cols == landmark_col))
        vals[hit] *= -1.0

    check = compare_linearization(_modified(A, flip), b, slam_gtsam.linearize_factors(dataset, x0))
    assert not check.passed
    assert check.mismatched_by_kind == {"prior": 0, "odometry": 0, "landmark": 1}
    (m,) = check.mismatches
    assert (m.kind, m.index, m.pose_id, m.other_id) == (
        "landmark",
        k,
        int(dataset.pose_idx[k]),
        int(dataset.landmark_idx[k]),
    )
    text = check.pretty_str()
    assert f"landmark {k} (pose {m.pose_id}, landmark {m.other_id})" in text
    assert "AᵢᵀAᵢ a" in text


def test_linearization_wrong_landmark_column_is_a_structure_error(linear):
    A, b = build_linear_system(linear)
    k = 3
    row = _observation_row(linear, k)
    j = int(linear.landmark_idx[k])
    wrong = (j + 1) % linear.n_landmarks
    first = linear.layout.landmark_columns(j)
    moved = linear.layout.landmark_columns(wrong)

    def shift(rows, cols, vals):
        in_rows = (rows == row) | (rows == row + 1)
        for c in (first, first + 1):
            cols[in_rows & (cols == c)] = moved + (c - first)

    check = compare_linearization(
        _modified(A, shift), b, slam_gtsam.linearize_factors(linear, np.zeros(linear.n_cols))
    )
    structure = next(c for c in check.criteria if c.name == "structure")
    assert not structure.passed, check.pretty_str()
    (m,) = check.mismatches
    assert (m.kind, m.index, m.other_id) == ("landmark", k, j)
    assert m.stray > 0


def test_linearization_over_whitened_odometry_flags_every_odometry_factor(linear):
    """Σ⁻¹ instead of Σ^{-1/2} on the odometry rows: every odometry factor, nothing else."""
    A, b = build_linear_system(linear)
    odometry_rows = slice(2, 2 * linear.n_poses)
    scale = np.ones(A.shape[0])
    scale[odometry_rows] = 3.0
    bad_A = scipy.sparse.diags_array(scale) @ A
    bad_b = scale * b
    check = compare_linearization(
        bad_A, bad_b, slam_gtsam.linearize_factors(linear, np.zeros(linear.n_cols))
    )
    assert check.mismatched_by_kind == {"prior": 0, "odometry": linear.n_odometry, "landmark": 0}
    assert [m.index for m in check.mismatches] == list(range(5))
    # (9 - 1) |H| against a bound of ~gamma |H|: some 1e13 times the rounding
    assert next(c for c in check.criteria if c.name.startswith("information")).value > 1e12


def test_linearization_missing_rows_fail_the_factor_count(linear):
    A, b = build_linear_system(linear)
    check = compare_linearization(
        A[2:], b[2:], slam_gtsam.linearize_factors(linear, np.zeros(linear.n_cols))
    )
    assert [c.name for c in check.criteria] == ["factor count"]
    assert not check.passed
    assert "rows cannot be matched" in check.pretty_str()


def test_linearization_json_lists_the_blocks(bearing):
    dataset, x0 = bearing
    A, b = linearize(dataset, x0)
    check = compare_linearization(2.0 * A, b, slam_gtsam.linearize_factors(dataset, x0))
    data = json.loads(json.dumps(check.to_json_dict()))
    assert data["passed"] is False
    assert data["mismatches"][0]["kind"] == "prior"
    np.testing.assert_allclose(
        data["mismatches"][0]["information_a"], check.mismatches[0].information_a, rtol=0
    )


# --------------------------------------------------------------------------------------
# Iterations
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def gn_runs(bearing):
    dataset, x0 = bearing
    native = gauss_newton(dataset, method="lu_colamd", initial=x0)
    gtsam = slam_gtsam.solve(dataset, slam_gtsam.GtsamConfig(optimizer="gn"), initial=x0)
    return native, gtsam


def test_iterations_agree_from_the_same_start(gn_runs, bearing):
    dataset, x0 = bearing
    native, gtsam = gn_runs
    check = compare_iterations(native, gtsam, dataset=dataset, initial=x0)
    assert check.passed, check.pretty_str()
    assert check.first_divergence is None
    assert len(check.relative) == len(gtsam.trace) + 1
    assert all("tolerance" in c.detail or "prediction" in c.detail for c in check.criteria)
    judged = {c.name: c.judged for c in check.criteria}
    assert judged == {"start cost": True, "iteration steps": True, "iteration costs": False}


def test_iterations_locate_the_first_divergence(gn_runs, bearing):
    dataset, x0 = bearing
    native, gtsam = gn_runs
    assert len(gtsam.trace) >= 3

    def steps_off_after_the_first(d, x, *, prior="unit"):
        A, b = linearize(d, x, prior=prior)
        return (A, b) if np.array_equal(x, x0) else (scipy.sparse.csr_array(A * 1.01), b)

    check = compare_iterations(
        native, gtsam, dataset=dataset, initial=x0, linearize_fn=steps_off_after_the_first
    )
    assert not check.passed
    assert check.first_divergence == 2
    assert "DISAGREE from iteration 2" in check.pretty_str()
    assert "<- first divergence" in check.pretty_str()


def test_iterations_different_start_is_iteration_zero(gn_runs, bearing):
    dataset, x0 = bearing
    _, gtsam = gn_runs
    other = gauss_newton(dataset, method="lu_colamd", initial=x0 + 0.05)
    check = compare_iterations(other, gtsam, dataset=dataset, initial=x0)
    assert check.first_divergence == 0
    assert not check.criteria[0].passed


def test_iterations_need_a_trace(linear):
    direct = slam_gtsam.solve(linear)
    with pytest.raises(ValueError, match="no iteration trace"):
        compare_iterations(direct, direct)


# --------------------------------------------------------------------------------------
# Marginals
# --------------------------------------------------------------------------------------


def test_native_marginals_match_a_dense_inverse(linear):
    A, _ = build_linear_system(linear)
    covariance = np.linalg.inv((A.T @ A).toarray())
    blocks = native_marginals(A, linear.layout, batch=3)
    layout = linear.layout
    expected_poses = np.array(
        [covariance[layout.pose_slice(i), layout.pose_slice(i)] for i in range(layout.n_poses)]
    )
    expected_landmarks = np.array(
        [
            covariance[layout.landmark_slice(j), layout.landmark_slice(j)]
            for j in range(layout.n_landmarks)
        ]
    )
    np.testing.assert_allclose(blocks.poses, expected_poses, rtol=0.0, atol=ORACLE_ATOL)
    np.testing.assert_allclose(blocks.landmarks, expected_landmarks, rtol=0.0, atol=ORACLE_ATOL)


def test_native_marginals_of_chosen_variables(linear):
    A, _ = build_linear_system(linear)
    every = native_marginals(A, linear.layout)
    some = native_marginals(A, linear.layout, poses=[3, 0], landmarks=[])
    np.testing.assert_array_equal(some.pose_ids, [3, 0])
    np.testing.assert_allclose(some.poses, every.poses[[3, 0]], rtol=1e-12)
    assert some.landmarks.shape == (0, 2, 2)
    with pytest.raises(ValueError, match="landmark 9 out of range"):
        native_marginals(A, linear.layout, landmarks=[9])


def test_native_marginals_without_scikit_sparse_use_superlu(linear, monkeypatch):
    import native.solvers.marginals

    A, _ = build_linear_system(linear)
    with_cholmod = native_marginals(A, linear.layout, poses=[0, 5], landmarks=[1])
    real_import = native.solvers.marginals.importlib.import_module

    def no_sksparse(name: str):
        if name.startswith("sksparse"):
            raise ImportError(name)
        return real_import(name)

    monkeypatch.setattr(native.solvers.marginals.importlib, "import_module", no_sksparse)
    with_superlu = native_marginals(A, linear.layout, poses=[0, 5], landmarks=[1])
    scale = np.abs(with_cholmod.poses).max()
    np.testing.assert_allclose(with_superlu.poses, with_cholmod.poses, atol=1e-12 * scale)
    np.testing.assert_allclose(with_superlu.landmarks, with_cholmod.landmarks, atol=1e-12 * scale)


def test_native_marginals_refuse_a_singular_information_matrix(linear):
    A, _ = build_linear_system(linear)
    keep = np.ones(A.shape[1])
    keep[linear.layout.landmark_slice(0)] = 0.0  # landmark 0 unobserved: AᵀA singular
    unobserved = scipy.sparse.csr_array(A @ scipy.sparse.diags_array(keep))
    with pytest.raises(ValueError, match="not positive definite"):
        native_marginals(unobserved, linear.layout, landmarks=[0])


def test_marginals_check_passes_and_flags_a_changed_block(bearing):
    dataset, _ = bearing
    x = gauss_newton(dataset, method="qr_colamd").state
    A, _ = linearize(dataset, x)
    native = native_marginals(A, dataset.layout)
    gtsam = slam_gtsam.marginals(dataset, x)
    check = compare_marginals(native, gtsam, system=A, layout=dataset.layout)
    assert check.passed, check.pretty_str()

    landmarks = native.landmarks.copy()
    landmarks[2] *= 1.0 + 1e-4
    broken = MarginalBlocks(native.pose_ids, native.poses, native.landmark_ids, landmarks)
    check = compare_marginals(broken, gtsam, system=A, layout=dataset.layout)
    assert not check.passed
    assert [(m.kind, m.index) for m in check.mismatches] == [("landmark", 2)]
    np.testing.assert_allclose(check.mismatches[0].relative_error, 1e-4, rtol=1e-3)
    assert "landmark 2: relative error" in check.pretty_str()


def test_marginals_check_refuses_different_variables(linear):
    A, _ = build_linear_system(linear)
    a = native_marginals(A, linear.layout, poses=[0, 1])
    b = native_marginals(A, linear.layout, poses=[0, 2])
    with pytest.raises(ValueError, match="different variables"):
        compare_marginals(a, b)


# --------------------------------------------------------------------------------------
# run_matrix bookkeeping
# --------------------------------------------------------------------------------------


def test_matrix_reference_choice_and_cells(linear):
    configs = (slam_gtsam.GtsamConfig(), slam_gtsam.GtsamConfig(ordering="natural"))
    result = run_matrix(linear, ["lu_colamd", "qr_colamd"], configs, reference="native:qr_colamd")
    assert result.passed, result.pretty_str()
    assert result.reference == "native:qr_colamd"
    assert len(result.versus_reference) == 3
    assert len(result.cells) == 4
    cell = result.cell("native:lu_colamd", "gtsam:direct/natural/multifrontal_cholesky")
    assert cell.passed
    assert result.iterations == ()  # linear: no iteration trace on the native side
    with pytest.raises(ValueError, match="unknown reference 'gtsam:nope'"):
        run_matrix(linear, ["lu_colamd"], reference="gtsam:nope")


@pytest.mark.parametrize(
    ("blas", "left_out"),
    [
        ("/usr/lib/x86_64-linux-gnu/blas/libblas.so.3.11.0", {"qr", "qr_colamd"}),
        ("/usr/lib/x86_64-linux-gnu/openblas-serial/libblas.so.3", set()),
        (None, set()),  # nothing mapped (no /proc): the SPQR methods stay
    ],
    ids=["reference", "openblas", "unknown"],
)
def test_default_methods_leave_spqr_out_on_the_reference_blas(linear, monkeypatch, blas, left_out):
    matrix = compare.checks.matrix
    installed = set(matrix.available_methods())
    monkeypatch.setattr(matrix, "_mapped_blas", lambda: [] if blas is None else [blas])
    reasons = matrix.left_out_methods(linear)
    assert set(reasons) & {"qr", "qr_colamd"} == left_out & installed
    assert set(matrix.default_native_methods(linear)) == installed - set(reasons)
    for method in left_out & installed:
        assert f"reference BLAS here ({blas})" in reasons[method]


def test_matrix_skips_what_does_not_apply(bearing, monkeypatch):
    dataset, _ = bearing
    monkeypatch.setattr(compare.checks.matrix, "PINV_MAX_COLS", 4)
    assert "pinv" not in compare.checks.matrix.default_native_methods(dataset)
    configs = (slam_gtsam.GtsamConfig(optimizer="direct"), slam_gtsam.GtsamConfig(optimizer="gn"))
    result = run_matrix(dataset, ["lu_colamd"], configs)
    assert [r.label for r in result.results] == [
        "native:gn/lu_colamd",
        "gtsam:gn/colamd/multifrontal_cholesky",
    ]
    assert len(result.skipped) == 1
    assert result.skipped[0].startswith("gtsam:direct/colamd/multifrontal_cholesky: ")
    assert len(result.iterations) == 1
    assert result.passed, result.pretty_str()


def test_matrix_json_and_worst_figures(linear):
    result = run_matrix(linear, ["lu_colamd"], marginal_variables=3)
    data = json.loads(json.dumps(result.to_json_dict()))
    assert data["passed"] is True
    assert data["marginals"]["criteria"][0]["name"] == "pose marginals"
    assert len(data["cells"]) == 1
    worst = result.worst_figures()
    assert set(worst) >= {"optimality", "separation", "pose shape", "offset", "cost"}
    assert set(worst) >= {"information AᵢᵀAᵢ", "pose marginals"}
    value, pair = worst["pose shape"]
    assert value == next(c.value for c in result.cells[0].criteria if c.name == "pose shape")
    assert pair == "native:lu_colamd vs gtsam:direct/colamd/multifrontal_cholesky"


def test_matrix_prior_weight_reaches_both_sides(linear):
    result = run_matrix(linear, ["lu_colamd"], prior="odom", marginal_variables=None)
    assert result.passed, result.pretty_str()
    unit = run_matrix(linear, ["lu_colamd"], marginal_variables=None)
    # The prior residual is zero at the optimum, so the estimate barely moves...
    np.testing.assert_allclose(result.results[0].state, unit.results[0].state, atol=1e-6)
    # ...but a wrong weight on one side only would break the linearization check.
    assert result.linearization is not None
    assert result.linearization.passed


@pytest.mark.parametrize(("n", "count"), [(10, 3), (10, 10), (10, 50), (1, 5), (7, 0)])
def test_spaced_ids(n, count):
    ids = spaced_ids(n, count)
    assert ids.size == min(n, count)
    assert np.all(np.diff(ids) > 0)
    if ids.size:
        assert ids[0] == 0
        assert ids[-1] == n - 1 or ids.size == 1
