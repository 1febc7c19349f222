"""The fixed normal-equations structure, the fused bearing-range evaluation, the solver
registry, and Gauss-Newton on the structure against Gauss-Newton on sparse products."""

from __future__ import annotations

import re

import numpy as np
import pytest
import scipy.sparse
from conftest import DATA_DIR, course_path

from native import Dataset, load
from native.course.bearing_range import (
    bearing_range,
    bearing_range_D_pose_landmark,
    bearing_range_with_jacobian,
)
from native.course.initialization import initial_state
from native.course.linear_system import PriorWeight, whitening
from native.course.linearization import cost, linearize, linearize_blocks
from native.course.structure import BlockGroup, normal_equations_pattern, system_structure
from native.solvers.gauss_newton import GaussNewtonConfig, gauss_newton
from native.solvers.registry import (
    METHODS,
    SOLVERS,
    SymbolicCache,
    available_methods,
    solve,
    solve_normal_equations,
    solver_spec,
)

PROJECT = ("sim_linear", "sim_linear_loop", "sim_bearing_range")

SUM_ORDER_RTOL = 1e-13
"""``A^T A`` summed per measurement block against scipy's sparse product: the same
products added in another order (a few ulps of the largest entry)."""

STEP_ATOL = 1e-9
"""Two Gauss-Newton runs whose normal equations differ by summation order [m]: cond(A^T A)
~1e9 amplifies 1e-16 relative differences to ~1e-10 m in the weak rigid offset."""


def _project(name: str) -> Dataset:
    return load(DATA_DIR / f"{name}.npz")


def _perturbed(dataset: Dataset, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return initial_state(dataset) + rng.normal(0.0, 0.05, dataset.n_cols)


def _assert_same_normal_equations(dataset: Dataset, prior: PriorWeight) -> None:
    structure = system_structure(dataset, prior)
    x = _perturbed(dataset)
    AtA, Atb = structure.normal_equations(linearize_blocks(dataset, x, structure.weights))
    A, b = linearize(dataset, x, prior=prior)
    expected = scipy.sparse.csc_array(A.T @ A)
    expected.sort_indices()
    np.testing.assert_array_equal(AtA.indptr, expected.indptr)
    np.testing.assert_array_equal(AtA.indices, expected.indices)
    scale = float(np.abs(expected.data).max())
    np.testing.assert_allclose(AtA.data, expected.data, rtol=0, atol=SUM_ORDER_RTOL * scale)
    Atb_expected = A.T @ b
    np.testing.assert_allclose(
        Atb, Atb_expected, rtol=0, atol=SUM_ORDER_RTOL * float(np.abs(Atb_expected).max())
    )
    np.testing.assert_array_equal(AtA.diagonal(), AtA.data[structure.pattern.diagonal])


@pytest.mark.parametrize("prior", ["unit", "odom"])
@pytest.mark.parametrize("name", PROJECT)
def test_normal_equations_from_blocks_equal_the_sparse_product(name: str, prior: str) -> None:
    _assert_same_normal_equations(_project(name), prior)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["2d_linear", "2d_nonlinear"])
def test_normal_equations_from_blocks_on_course_files(name: str) -> None:
    # isotropic course covariances: x and y decouple, and the pattern must drop the
    # couplings as the sparse product does (half the entries of dense 2x2 blocks)
    _assert_same_normal_equations(load(course_path(name)), "unit")


@pytest.mark.parametrize("name", ["sim_linear", "sim_bearing_range"])
def test_normal_equations_with_pairs_observed_twice(name: str) -> None:
    # every observation twice: each (pose, landmark) block sums two J^T J
    from native.schema.dataset import from_arrays

    dataset = _project(name)
    arrays = dataset.to_npz_dict()
    arrays["observations"] = np.concatenate([arrays["observations"]] * 2)
    twice = from_arrays(arrays, dataset.model, name=f"{name}_twice")
    assert system_structure(twice).observations.pair is not None
    assert system_structure(dataset).observations.pair is None
    _assert_same_normal_equations(twice, "unit")


def test_pattern_leaves_out_masked_entries() -> None:
    # two variables, one measurement with a diagonal whitening: x and y never couple
    from native import StateLayout

    mask = np.array([[True, False, True, False], [False, True, False, True]])
    one = np.array([0]), np.array([1])
    pattern, (entries,) = normal_equations_pattern(StateLayout(2, 0), [BlockGroup(*one, mask)])
    dense = np.zeros((4, 4))
    dense[np.array([0, 0, 2, 2]), np.array([0, 2, 0, 2])] = 1
    dense[np.array([1, 1, 3, 3]), np.array([1, 3, 1, 3])] = 1
    expected = scipy.sparse.csc_array(dense)
    assert pattern.nnz == 8, pattern.nnz
    np.testing.assert_array_equal(pattern.indptr, expected.indptr)
    np.testing.assert_array_equal(pattern.indices, expected.indices)
    assert int(np.sum(entries == pattern.nnz)) == 8  # the 8 couplings map to the spare bin


def test_fused_bearing_range_equals_the_separate_functions() -> None:
    rng = np.random.default_rng(11)
    robot = rng.normal(0.0, 5.0, (200, 2))
    landmark = robot + rng.normal(0.0, 3.0, (200, 2))
    h, H = bearing_range_with_jacobian(robot, landmark)
    np.testing.assert_allclose(h, bearing_range(robot, landmark), rtol=1e-15, atol=0)
    np.testing.assert_allclose(
        H, bearing_range_D_pose_landmark(robot, landmark), rtol=1e-15, atol=0
    )


def test_whitening_is_the_linearization_s() -> None:
    dataset = _project("sim_bearing_range")
    w = whitening(dataset, "odom")
    A, _ = linearize(dataset, initial_state(dataset), prior="odom")
    np.testing.assert_allclose(A[:2, :2].toarray(), w.prior, rtol=1e-15)
    np.testing.assert_allclose(w.prior, w.odometry, rtol=0)


# --------------------------------------------------------------------------------------
# The registry
# --------------------------------------------------------------------------------------


def test_registry_is_the_method_list() -> None:
    assert tuple(SOLVERS) == METHODS
    for name, spec in SOLVERS.items():
        assert spec.name == name
        assert spec.factorizes in ("A", "AtA")
        assert spec.description
        assert spec.library
        assert spec.ordering
        assert (spec.requirement is None) == (spec.module is None), name
    with pytest.raises(ValueError, match="unknown solver 'nope'"):
        solver_spec("nope")


@pytest.mark.parametrize("method", METHODS)
def test_spec_says_which_factor_the_solver_keeps(method: str) -> None:
    if method not in available_methods():
        pytest.skip(f"{method}: {SOLVERS[method].requirement}")
    dataset = _project("sim_linear")
    A, b = linearize(dataset, np.zeros(dataset.n_cols))
    solution = solve(A, b, method)
    spec = SOLVERS[method]
    assert solution.factor_name == spec.factor, (solution.factor_name, spec.factor)
    if spec.factorizes == "AtA":
        AtA = scipy.sparse.csc_array(A.T @ A)
        direct = solve_normal_equations(AtA, A.T @ b, method, seconds=0.25)
        np.testing.assert_allclose(direct.x, solution.x, rtol=0, atol=STEP_ATOL)
        assert direct.timings["normal_equations"] == 0.25
    else:
        with pytest.raises(ValueError, match="factorizes A itself"):
            solve_normal_equations(scipy.sparse.csc_array(A.T @ A), A.T @ b, method)


def test_symbolic_cache_reuses_a_fixed_structure_without_hashing() -> None:
    pytest.importorskip("sksparse.cholmod")
    dataset = _project("sim_bearing_range")
    structure = system_structure(dataset)
    cache = SymbolicCache()
    for x in (_perturbed(dataset, 1), _perturbed(dataset, 2), _perturbed(dataset, 3)):
        AtA, Atb = structure.normal_equations(linearize_blocks(dataset, x, structure.weights))
        solve_normal_equations(AtA, Atb, "cholmod", reuse=cache)
    assert cache.hits == 2


def _bearing_range_normal_equations(seed: int = 3) -> tuple[scipy.sparse.csc_array, np.ndarray]:
    """``(A^T A, A^T b)`` of sim_bearing_range at a perturbed start."""
    dataset = _project("sim_bearing_range")
    structure = system_structure(dataset)
    return structure.normal_equations(
        linearize_blocks(dataset, _perturbed(dataset, seed), structure.weights)
    )


def test_deferred_factor_is_the_eager_one() -> None:
    pytest.importorskip("sksparse.cholmod")
    AtA, Atb = _bearing_range_normal_equations()
    eager = solve_normal_equations(AtA, Atb, "cholmod")
    deferred = solve_normal_equations(AtA, Atb, "cholmod", reuse=SymbolicCache(defer_factor=True))
    assert deferred.factor is None
    assert deferred.factor_nnz is None
    assert deferred.deferred_factor is not None
    exported = deferred.with_factor()
    assert exported.deferred_factor is None
    assert exported.factor_nnz == eager.factor_nnz
    np.testing.assert_allclose(exported.factor.toarray(), eager.factor.toarray(), rtol=1e-12)
    np.testing.assert_allclose(deferred.x, eager.x, rtol=1e-10, atol=1e-12)
    assert eager.with_factor() is eager


def test_deferred_factor_survives_a_later_in_place_refactorization() -> None:
    # defer_factor refactorizes one CHOLMOD factor in place: the first solution's export
    # must still be the factor of its own matrix, not of the second one
    pytest.importorskip("sksparse.cholmod")
    dataset = _project("sim_bearing_range")
    structure = system_structure(dataset)
    cache = SymbolicCache(defer_factor=True, repeated=True)
    systems = [
        structure.normal_equations(linearize_blocks(dataset, x, structure.weights))
        for x in (_perturbed(dataset, 1), _perturbed(dataset, 2))
    ]
    first, second = (solve_normal_equations(*system, "cholmod", reuse=cache) for system in systems)
    for solution, system in ((first, systems[0]), (second, systems[1]), (first, systems[0])):
        eager = solve_normal_equations(*system, "cholmod")
        exported = solution.with_factor()
        scale = float(np.abs(eager.factor.data).max())
        np.testing.assert_allclose(
            exported.factor.toarray(), eager.factor.toarray(), rtol=0, atol=1e-13 * scale
        )
    assert not np.allclose(first.x, second.x)


def _nesdis_cache(**kwargs: object) -> SymbolicCache:
    """A repeated-run cache that takes the supernodal NESDIS branch at any size."""
    cache = SymbolicCache(repeated=True, variable_size=2, **kwargs)  # type: ignore[arg-type]
    cache.supernodal_min_cols = 1
    return cache


def test_prepermutation_is_the_matrix_permuted_by_whole_variables() -> None:
    pytest.importorskip("sksparse.cholmod")
    import sksparse.cholmod

    from native.solvers.cholmod import Prepermutation

    AtA, _ = _bearing_range_normal_equations()
    pre = Prepermutation.of(sksparse.cholmod, AtA, "nesdis", 2)
    p = pre.permutation
    np.testing.assert_array_equal(np.sort(p), np.arange(AtA.shape[0]))
    np.testing.assert_array_equal(p[1::2], p[0::2] + 1)  # each variable's x then y
    assert np.all(p[0::2] % 2 == 0)
    permuted = pre.matrix(AtA)
    assert permuted.has_sorted_indices
    np.testing.assert_array_equal(permuted.toarray(), AtA.toarray()[np.ix_(p, p)])
    with pytest.raises(ValueError, match="not whole variables of 3 columns"):
        Prepermutation.of(sksparse.cholmod, AtA, "nesdis", 3)


def test_prepermuted_solve_is_the_direct_one() -> None:
    # the supernodal NESDIS branch with the variable order: the same step and a factor of
    # A^T A in the reported permutation, deferred or not
    pytest.importorskip("sksparse.cholmod")
    AtA, Atb = _bearing_range_normal_equations()
    direct = solve_normal_equations(AtA, Atb, "cholmod")
    for cache in (_nesdis_cache(), _nesdis_cache(defer_factor=True)):
        solution = solve_normal_equations(AtA, Atb, "cholmod", reuse=cache).with_factor()
        assert cache.prepermutation is not None
        np.testing.assert_allclose(solution.x, direct.x, rtol=0, atol=STEP_ATOL)
        L, P = solution.factor.toarray(), solution.column_permutation
        expected = AtA.toarray()[np.ix_(P, P)]
        np.testing.assert_allclose(L @ L.T, expected, rtol=0, atol=1e-10 * np.abs(expected).max())


def test_uncoupled_variables_are_not_prepermuted() -> None:
    # the linear model's x and y are independent problems: no variable order, no
    # supernodal (amalgamating them was 100x slower on the 1e6 rung), the same step
    pytest.importorskip("sksparse.cholmod")
    from native.schema.dataset import from_arrays
    from native.solvers.cholmod import coupled_variables

    arrays = _project("sim_linear").to_npz_dict()
    for key in ("sigma_odom", "sigma_landmark"):  # isotropic: x and y decouple
        arrays[key] = np.diag(np.diag(arrays[key]))
    dataset = from_arrays(arrays, "linear", name="sim_linear_isotropic")
    A, b = linearize(dataset, np.zeros(dataset.n_cols))
    AtA = scipy.sparse.csc_array(A.T @ A)
    AtA.sort_indices()
    assert not coupled_variables(AtA, 2)
    assert coupled_variables(_bearing_range_normal_equations()[0], 2)
    cache = _nesdis_cache()
    solution = solve_normal_equations(AtA, A.T @ b, "cholmod", reuse=cache)
    assert cache.prepermutation is None
    direct = solve_normal_equations(AtA, A.T @ b, "cholmod")
    np.testing.assert_allclose(solution.x, direct.x, rtol=0, atol=STEP_ATOL)


def test_deferred_factor_still_refuses_an_indefinite_matrix() -> None:
    pytest.importorskip("sksparse.cholmod")
    indefinite = scipy.sparse.csc_array(np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0, 0, 1]]))
    for cache in (SymbolicCache(), SymbolicCache(defer_factor=True)):
        with pytest.raises(np.linalg.LinAlgError, match="not positive definite"):
            solve_normal_equations(indefinite, np.ones(3), "cholmod", reuse=cache)


def test_gauss_newton_exports_the_kept_factor() -> None:
    pytest.importorskip("sksparse.cholmod")
    result = gauss_newton(_project("sim_bearing_range"), method="cholmod")
    assert isinstance(result.factor, scipy.sparse.csc_array)
    assert result.factor_nnz == result.factor.nnz > 0


def test_landmark_halves_are_the_whitened_jacobians() -> None:
    dataset = _project("sim_bearing_range")
    weights = whitening(dataset, "unit")
    blocks = linearize_blocks(dataset, _perturbed(dataset), weights)
    J, L = blocks.obs_jacobians, blocks.obs_landmark_jacobians
    assert J is not None
    assert L is not None
    np.testing.assert_allclose(L.transpose(2, 0, 1), J[:, :, 2:], rtol=1e-14, atol=0)
    np.testing.assert_array_equal(J[:, :, :2], -J[:, :, 2:])
    assert (
        linearize_blocks(
            _project("sim_linear"),
            np.zeros(_project("sim_linear").n_cols),
            whitening(_project("sim_linear"), "unit"),
        ).obs_landmark_jacobians
        is None
    )


# --------------------------------------------------------------------------------------
# Gauss-Newton: structure path against the stand-in (sparse product) path
# --------------------------------------------------------------------------------------


def _products_only(dataset: Dataset, x: np.ndarray, *, prior: PriorWeight = "unit"):
    """`linearize` itself, but not by identity: gauss_newton then takes the generic path."""
    return linearize(dataset, x, prior=prior)


@pytest.mark.parametrize("lm", [False, True])
@pytest.mark.parametrize("method", ["lu_colamd", "cholmod", "qr_colamd"])
def test_gauss_newton_on_the_structure_matches_the_generic_path(method: str, lm: bool) -> None:
    if method not in available_methods():
        pytest.skip(f"{method}: {SOLVERS[method].requirement}")
    dataset = _project("sim_bearing_range")
    config = GaussNewtonConfig(lm=lm)
    fast = gauss_newton(dataset, method=method, config=config)
    generic = gauss_newton(dataset, method=method, config=config, linearize_fn=_products_only)
    assert fast.iterations == generic.iterations, (fast.iterations, generic.iterations)
    assert fast.converged
    assert generic.converged
    np.testing.assert_allclose(fast.state, generic.state, rtol=0, atol=STEP_ATOL)
    np.testing.assert_allclose(fast.cost, cost(dataset, fast.state), rtol=1e-15)
    assert fast.timings["structure"] > 0.0
    assert generic.timings["structure"] == 0.0


# --------------------------------------------------------------------------------------
# The benchmark's Gauss-Newton and end-to-end rows
# --------------------------------------------------------------------------------------


def test_benchmark_prints_gauss_newton_and_end_to_end_rows(capsys) -> None:
    from native.benchmark import main as benchmark_main

    argv = [str(DATA_DIR / "sim_linear.npz"), "--repeats", "1", "--methods", "lu_colamd"]
    argv += ["--skip-course-build", "--nonlinear", str(DATA_DIR / "sim_bearing_range.npz")]
    assert benchmark_main(argv) == 0
    out = capsys.readouterr().out
    iterations = gauss_newton(_project("sim_bearing_range"), method="lu_colamd").iterations
    row = re.search(r"^gn/lu_colamd\s+(\d+)\s+[0-9.]+", out, re.MULTILINE)
    assert row is not None, out
    assert int(row.group(1)) == iterations
    assert re.search(r"^  lu_colamd\s+median [0-9.]+ ms", out, re.MULTILINE), out
    gap = re.search(r"least_squares exact .*max \|x - x_gn\| ([0-9.e+-]+) m", out)
    assert gap is not None, out
    assert float(gap.group(1)) < 1e-6  # scipy's exact trust region reaches the same optimum


def test_benchmark_refuses_a_linear_nonlinear_file(capsys) -> None:
    from native.benchmark import main as benchmark_main

    path = str(DATA_DIR / "sim_linear.npz")
    assert benchmark_main([path, "--nonlinear", path, "--skip-course-build"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "needs a bearing-range dataset" in err[0]


def test_repeated_cache_switches_to_metis_earlier() -> None:
    from native.solvers.cholmod import CHOLMOD_METIS_MIN_COLS, CHOLMOD_METIS_MIN_COLS_REPEATED

    assert CHOLMOD_METIS_MIN_COLS_REPEATED < CHOLMOD_METIS_MIN_COLS
    assert SymbolicCache().metis_min_cols == CHOLMOD_METIS_MIN_COLS
    assert SymbolicCache(repeated=True).metis_min_cols == CHOLMOD_METIS_MIN_COLS_REPEATED


def test_repeated_cache_goes_supernodal_nesdis_for_large_runs() -> None:
    from native.solvers.cholmod import (
        CHOLMOD_METIS_MIN_COLS,
        CHOLMOD_METIS_MIN_COLS_REPEATED,
        CHOLMOD_SUPERNODAL_MIN_COLS_REPEATED,
    )

    repeated, single = SymbolicCache(repeated=True), SymbolicCache()
    big = max(CHOLMOD_SUPERNODAL_MIN_COLS_REPEATED, CHOLMOD_METIS_MIN_COLS)
    assert repeated.choice(CHOLMOD_METIS_MIN_COLS_REPEATED - 1) == ("simplicial", "amd")
    assert repeated.choice(CHOLMOD_METIS_MIN_COLS_REPEATED) == ("simplicial", "metis")
    assert repeated.choice(big) == ("supernodal", "nesdis")
    assert single.choice(big) == ("simplicial", "metis")  # one solve: never supernodal


@pytest.mark.parametrize("n_possible", [50, 10**9])
def test_unique_inverse_is_numpys(n_possible: int) -> None:
    from native.course.structure import _unique_inverse

    keys = np.random.default_rng(5).integers(0, 50, size=40) * (n_possible // 50)
    unique, inverse = _unique_inverse(keys, n_possible)
    expected, expected_inverse = np.unique(keys, return_inverse=True)
    np.testing.assert_array_equal(unique, expected)
    np.testing.assert_array_equal(inverse, expected_inverse)
    np.testing.assert_array_equal(unique[inverse], keys)
