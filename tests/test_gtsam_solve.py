"""slam_gtsam.solve: course solutions, every ordering/solver/optimizer, the heading hold,
the iteration trace, timings and marginals."""

from __future__ import annotations

import functools
import itertools

import gtsam
import numpy as np
import pytest
import scipy.optimize
import scipy.sparse
from conftest import course_path
from helpers import random_linear_dataset, tiny_dataset

from native.schema.dataset import Dataset, DatasetError, load
from slam_gtsam import (
    GtsamConfig,
    build_graph,
    configurations,
    initial_state,
    linear_system,
    marginals,
    solve,
    values_from_state,
)
from slam_gtsam.factor import factor_columns
from slam_gtsam.optimize import ordering_for

CHI2_SIGMAS = 5.0
"""The estimation error e = x̂ - x_true of a correctly weighted least-squares problem has
covariance (AᵀA)⁻¹, so ‖A e‖² is χ² with N degrees of freedom (mean N, sd √(2N)); the
course files were simulated with their stated covariances. ±5 sd fails by chance with
probability ~1e-6 and catches any mis-weighted or biased solution."""

CONFIG_SPREAD = 1e-9
"""All orderings/linear solvers (and undamped optimizers) agree to this [m]: measured
spread 2e-10 m on ``2d_linear`` (the weakly determined rigid offset, see issue 5), 1e-11
on the loop, 1e-12 on ``2d_nonlinear``."""

SHAPE_SPREAD = 1e-9
"""Shape (state minus its own r0) agreement [m]; measured ≤ 3e-10 including LM."""

LM_OFFSET = 1e-5
"""LM's damped steps leave the rigid offset |r0| up to this far [m] from the undamped
solution on the linear course files (measured 1.7e-6 on ``2d_linear``); see
`GtsamConfig.lm_lambda_initial`."""

HEADING_EXACT = 1e-8
"""The soft heading hold must move x/y less than this [m] from an exact heading-free
formulation (measured ~2e-11 m on ``2d_nonlinear``)."""

SCIPY_AGREEMENT = 1e-8
"""GTSAM's optimum vs `scipy.optimize.least_squares` (xtol/ftol/gtol 1e-15), shape only
[m]: scipy stops on ftol with the weakly determined rigid offset still ~3e-7 m out, which
the cost cannot resolve; the exact optimum has r0 at the prior's mean, checked apart."""

MARGINAL_RTOL = 1e-9
"""Marginal blocks vs a dense inverse on small problems, relative to the largest
covariance entry: two different factorizations of the same AᵀA, measured 1e-10."""

MARGINAL_ATOL = 1e-8
"""Marginal blocks vs a dense inverse of the (x, y) AᵀA [m²], entries ~1: measured 3e-10
(the unit prior's weak gauge costs a few digits)."""


def _shape(x: np.ndarray) -> np.ndarray:
    return x - np.tile(x[:2], x.size // 2)


def _assert_states_close(actual: np.ndarray, expected: np.ndarray, atol: float, what: str) -> None:
    np.testing.assert_allclose(actual, expected, rtol=0, atol=atol, err_msg=what)


# --------------------------------------------------------------------------------------
# Linear model
# --------------------------------------------------------------------------------------


def test_solution_error_is_chi_square_consistent(course_file):
    dataset = load(course_file)
    result = solve(dataset)
    a, _ = linear_system(dataset, result.state)
    e = result.state - dataset.gt_state
    statistic = float(np.sum((a @ e) ** 2))
    n = dataset.n_cols
    half_width = CHI2_SIGMAS * np.sqrt(2 * n)
    assert n - half_width < statistic < n + half_width, (statistic, n, half_width)
    # The unit prior holds r0 exactly at the origin (every other factor is translation
    # invariant), as the ground truth's r0 is.
    np.testing.assert_allclose(result.trajectory[0], dataset.gt_traj[0], rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ["2d_linear", "2d_linear_loop"])
def test_every_direct_ordering_and_solver_agrees(name):
    dataset = load(course_path(name))
    direct = [c for c in configurations("linear") if c.optimizer == "direct"]
    if name == "2d_linear":
        # Householder QR on the natural ordering's large fronts takes ~2 s a solve here;
        # the loop file runs those two combinations.
        direct = [c for c in direct if not (c.ordering == "natural" and "qr" in c.linear_solver)]
    reference = solve(dataset, direct[0])
    for config in direct[1:]:
        result = solve(dataset, config)
        assert result.method == config.label
        assert result.factor_nnz > 0
        _assert_states_close(result.state, reference.state, CONFIG_SPREAD, config.label)
        np.testing.assert_allclose(result.cost, reference.cost, rtol=1e-12, err_msg=config.label)


def test_optimizers_on_the_linear_model(linear_course_file):
    dataset = load(linear_course_file)
    reference = solve(dataset)
    for optimizer in ("gn", "dogleg", "lm"):
        result = solve(dataset, GtsamConfig(optimizer=optimizer))
        assert result.converged, result.notes
        _assert_states_close(_shape(result.state), _shape(reference.state), SHAPE_SPREAD, optimizer)
        atol = LM_OFFSET if optimizer == "lm" else CONFIG_SPREAD
        _assert_states_close(result.state, reference.state, atol, optimizer)


def test_direct_solution_does_not_depend_on_the_start():
    rng = np.random.default_rng(41)
    dataset = random_linear_dataset(rng, n_poses=8, n_landmarks=4, n_observations=20)
    a = solve(dataset).state
    b = solve(dataset, initial=rng.normal(0.0, 10.0, size=dataset.n_cols)).state
    _assert_states_close(b, a, 1e-10, "direct solve from two starts")


def test_direct_solution_equals_dense_least_squares():
    rng = np.random.default_rng(42)
    dataset = random_linear_dataset(rng, n_poses=8, n_landmarks=4, n_observations=20)
    for prior in ("unit", "odom"):
        result = solve(dataset, GtsamConfig(prior=prior))
        a, b = linear_system(dataset, np.zeros(dataset.n_cols), prior=prior)
        expected = np.linalg.lstsq(a.toarray(), b, rcond=None)[0]
        _assert_states_close(result.state, expected, 1e-10, prior)


def test_direct_timings_and_factor():
    result = solve(load(course_path("2d_linear_loop")))
    assert set(result.timings) == {
        "build",
        "linearize",
        "ordering",
        "eliminate",
        "back_substitute",
        "total",
    }
    assert result.timings["total"] >= sum(v for k, v in result.timings.items() if k != "total")
    assert result.backend == "gtsam"
    assert result.iterations == 1
    assert result.trace == ()
    assert 0 < result.factor_nnz < load(course_path("2d_linear_loop")).n_cols ** 2


@pytest.mark.parametrize(("model", "optimizer"), [("linear", "direct"), ("bearing_range", "gn")])
def test_a_given_graph_is_used_as_built_and_left_as_it_was(model, optimizer):
    dataset = tiny_dataset(model, np.random.default_rng(7))
    config = GtsamConfig(optimizer=optimizer).resolved(dataset.model)
    fg = build_graph(
        dataset,
        config.prior,
        heading_sigma=config.heading_sigma,
        odometry_heading_sigma=config.odometry_heading_sigma,
    )
    n_factors = fg.graph.size()
    own, shared = solve(dataset, config), solve(dataset, config, graph=fg)
    assert shared.timings["build"] == 0.0
    assert own.timings["build"] > 0.0
    assert fg.graph.size() == n_factors
    np.testing.assert_allclose(shared.trajectory, own.trajectory, rtol=0, atol=1e-12)
    np.testing.assert_allclose(shared.landmarks, own.landmarks, rtol=0, atol=1e-12)
    assert shared.cost == pytest.approx(own.cost, rel=1e-12)
    assert shared.iterations == own.iterations


@pytest.mark.parametrize(
    "config",
    [c for c in configurations("linear") if c.optimizer == "direct" or c.ordering == "natural"],
    ids=lambda c: c.label.replace("/", "-"),
)
def test_factor_is_the_triangular_root_of_the_information(config):
    """Rᵀ R = Pᵀ AᵀA P, with P the ordering GTSAM eliminated in."""
    rng = np.random.default_rng(48)
    dataset = random_linear_dataset(rng, n_poses=9, n_landmarks=5, n_observations=25)
    result = solve(dataset, config)
    r = result.factor
    assert r.shape == (dataset.n_cols, dataset.n_cols)
    assert scipy.sparse.tril(r, k=-1).nnz == 0
    assert result.factor_nnz == r.nnz
    graph = build_graph(dataset).graph
    if config.optimizer == "direct":
        graph = graph.linearize(values_from_state(dataset, result.state))
    perm = factor_columns(dataset, ordering_for(config.ordering, dataset, graph))
    np.testing.assert_array_equal(np.sort(perm), np.arange(dataset.n_cols))
    a, _ = linear_system(dataset, result.state)
    information = (a.T @ a).toarray()[np.ix_(perm, perm)]
    np.testing.assert_allclose(
        (r.T @ r).toarray(), information, rtol=0, atol=1e-10 * np.abs(information).max()
    )


def test_initial_state_of_wrong_size_is_reported():
    dataset = random_linear_dataset(np.random.default_rng(43))
    with pytest.raises(DatasetError, match="initial state"):
        solve(dataset, initial=np.zeros(3))


def test_direct_optimizer_on_bearing_range_is_reported():
    dataset = tiny_dataset("bearing_range", np.random.default_rng(44))
    with pytest.raises(DatasetError, match="direct"):
        solve(dataset, GtsamConfig(optimizer="direct"))


# --------------------------------------------------------------------------------------
# Bearing-range model
# --------------------------------------------------------------------------------------


def test_every_nonlinear_configuration_converges_to_one_optimum(nonlinear_course_file):
    dataset = load(nonlinear_course_file)
    reference = solve(dataset)
    assert reference.method == "gn/colamd/multifrontal_cholesky"
    for config in configurations("bearing_range"):
        result = solve(dataset, config)
        assert result.converged, (config.label, result.notes)
        _assert_states_close(result.state, reference.state, CONFIG_SPREAD, config.label)
        np.testing.assert_allclose(result.cost, reference.cost, rtol=1e-12, err_msg=config.label)


def test_gtsam_default_tolerances_stop_early(nonlinear_course_file):
    """GTSAM's 1e-5 tolerances stop GN after 3 iterations, ~7e-6 m short of the optimum."""
    dataset = load(nonlinear_course_file)
    early = solve(dataset, GtsamConfig(relative_error_tol=1e-5, absolute_error_tol=1e-5))
    converged = solve(dataset)
    assert early.iterations == 3
    assert converged.iterations > 3
    assert np.abs(early.state - converged.state).max() > 1e-6


def _exact_graph(dataset: Dataset) -> gtsam.NonlinearFactorGraph:
    """The course's model with no heading at all: Point2 robots, a CustomFactor for the
    bearing-range measurement (test aid only), GTSAM's own prior and odometry factors."""
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPoint2(0, np.zeros(2), gtsam.noiseModel.Unit.Create(2)))
    odometry = gtsam.noiseModel.Gaussian.Covariance(dataset.sigma_odom, False)
    for t, d in enumerate(dataset.odom):
        graph.add(gtsam.BetweenFactorPoint2(t, t + 1, d, odometry))
    landmark = gtsam.noiseModel.Gaussian.Covariance(dataset.sigma_landmark, False)

    def error(z: np.ndarray, this, values, jacobians):
        r = values.atPoint2(this.keys()[0])
        lm = values.atPoint2(this.keys()[1])
        d = lm - r
        q = float(d @ d)
        rho = np.sqrt(q)
        if jacobians is not None:
            h_r = np.array([[d[1] / q, -d[0] / q], [-d[0] / rho, -d[1] / rho]])
            jacobians[0] = h_r
            jacobians[1] = -h_r
        bearing = np.arctan2(d[1], d[0]) - z[0]
        return np.array([(bearing + np.pi) % (2 * np.pi) - np.pi, rho - z[1]])

    for i, j, z in zip(dataset.pose_idx, dataset.landmark_idx, dataset.measurements, strict=True):
        graph.add(
            gtsam.CustomFactor(
                landmark,
                [int(i), dataset.n_poses + int(j)],
                functools.partial(error, np.array(z)),
            )
        )
    return graph


def _solve_exact(dataset: Dataset) -> np.ndarray:
    """Gauss-Newton on `_exact_graph` for a fixed 15 iterations: no stopping rule, so it
    runs into rounding (it converges ×~30 per iteration here)."""
    graph = _exact_graph(dataset)
    values = gtsam.Values()
    for k, p in enumerate(initial_state(dataset).reshape(-1, 2)):
        values.insert(k, p)
    optimizer = gtsam.GaussNewtonOptimizer(graph, values, gtsam.GaussNewtonParams())
    for _ in range(15):
        optimizer.iterate()
    return gtsam.utilities.extractPoint2(optimizer.values()).reshape(-1)


def test_heading_hold_moves_xy_less_than_tolerance(nonlinear_course_file):
    dataset = load(nonlinear_course_file)
    exact = _solve_exact(dataset)
    held = solve(dataset).state
    difference = np.abs(held - exact).max()
    assert difference < HEADING_EXACT, difference
    # The check is sensitive: a looser hold lets bearings rotate the robots visibly.
    loose = solve(dataset, GtsamConfig(heading_sigma=1e-4, odometry_heading_sigma=1e-4)).state
    assert np.abs(loose - exact).max() > HEADING_EXACT


def test_optimum_is_a_stationary_point_of_the_course_system(nonlinear_course_file):
    """The Gauss-Newton step of the course's (x, y) system at GTSAM's optimum is ~0."""
    dataset = load(nonlinear_course_file)
    x = solve(dataset).state
    a, b = linear_system(dataset, x)
    step = np.linalg.lstsq(a.toarray(), b, rcond=None)[0]
    assert np.abs(step).max() < HEADING_EXACT, np.abs(step).max()


def _whitened_residual(dataset: Dataset, x: np.ndarray) -> np.ndarray:
    w_odom = _sym_inv_sqrt(dataset.sigma_odom)
    w_lm = _sym_inv_sqrt(dataset.sigma_landmark)
    r = x[: 2 * dataset.n_poses].reshape(-1, 2)
    lm = x[2 * dataset.n_poses :].reshape(-1, 2)
    d = lm[dataset.landmark_idx] - r[dataset.pose_idx]
    z = dataset.measurements
    bearing = (z[:, 0] - np.arctan2(d[:, 1], d[:, 0]) + np.pi) % (2 * np.pi) - np.pi
    obs = np.column_stack([bearing, z[:, 1] - np.hypot(d[:, 0], d[:, 1])])
    odom = dataset.odom - np.diff(r, axis=0)
    return np.concatenate([-r[0], (odom @ w_odom.T).ravel(), (obs @ w_lm.T).ravel()])


def _sym_inv_sqrt(sigma: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eigh(sigma)
    return (v / np.sqrt(w)) @ v.T


@pytest.mark.parametrize("optimizer", ["gn", "lm", "dogleg"])
def test_optimum_matches_scipy_least_squares_full_covariance(optimizer):
    rng = np.random.default_rng(45)
    dataset = tiny_dataset("bearing_range", rng, n_poses=12, n_landmarks=5, full_cov=True)
    x0 = initial_state(dataset)
    expected = scipy.optimize.least_squares(
        lambda x: _whitened_residual(dataset, x), x0, xtol=1e-15, ftol=1e-15, gtol=1e-15
    )
    result = solve(dataset, GtsamConfig(optimizer=optimizer), initial=x0)
    _assert_states_close(_shape(result.state), _shape(expected.x), SCIPY_AGREEMENT, optimizer)
    np.testing.assert_allclose(result.trajectory[0], [0.0, 0.0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(result.cost, 2 * expected.cost, rtol=1e-12)


def test_trace_records_every_iteration(nonlinear_course_file):
    dataset = load(nonlinear_course_file)
    x0 = initial_state(dataset)
    result = solve(dataset, GtsamConfig(optimizer="lm"), initial=x0)
    trace = result.trace
    assert result.iterations == len(trace) >= 2
    assert [r.iteration for r in trace] == list(range(1, len(trace) + 1))
    np.testing.assert_allclose(
        trace[0].cost_before, float(np.sum(_whitened_residual(dataset, x0) ** 2)), rtol=1e-12
    )
    for before, after in itertools.pairwise(trace):
        assert after.cost_before == before.cost_after
    assert trace[-1].cost_after == result.cost
    assert trace[0].cost_after < trace[0].cost_before
    assert all(r.damping is not None and r.damping > 0 for r in trace)
    assert all(np.isfinite(r.step_norm) and "iterate" in r.timings for r in trace)
    assert set(result.timings) == {"build", "ordering", "optimize", "iterate", "glue", "total"}
    t = result.timings
    assert 0.0 < t["iterate"] <= t["optimize"]
    np.testing.assert_allclose(t["iterate"] + t["glue"], t["optimize"], rtol=1e-12)
    assert t["iterate"] == pytest.approx(sum(r.timings["iterate"] for r in trace), rel=1e-9)
    assert result.factor_nnz > 0
    assert any("heading hold" in note for note in result.notes)


def test_max_iterations_stops_and_says_so(nonlinear_course_file):
    dataset = load(nonlinear_course_file)
    result = solve(dataset, GtsamConfig(max_iterations=2))
    assert result.iterations == 2
    assert not result.converged
    assert any("max_iterations=2" in note for note in result.notes)


# --------------------------------------------------------------------------------------
# Marginals
# --------------------------------------------------------------------------------------


def _dense_covariance(dataset: Dataset, x: np.ndarray, prior: str = "unit") -> np.ndarray:
    a, _ = linear_system(dataset, x, prior=prior)
    return np.linalg.inv((a.T @ a).toarray())


@pytest.mark.parametrize("model", ["linear", "bearing_range"])
def test_marginals_equal_inverse_information(model):
    rng = np.random.default_rng(46)
    dataset = tiny_dataset(model, rng, n_poses=10, n_landmarks=4, full_cov=True)
    x = solve(dataset).state
    cov = _dense_covariance(dataset, x, prior="odom")
    blocks = marginals(dataset, x, pose_ids=[7, 0, 7], landmark_ids=[3, 1], prior="odom")
    np.testing.assert_array_equal(blocks.pose_ids, [7, 0, 7])
    atol = MARGINAL_RTOL * np.abs(cov).max()
    for row, i in enumerate(blocks.pose_ids):
        s = dataset.layout.pose_slice(int(i))
        np.testing.assert_allclose(blocks.poses[row], cov[s, s], rtol=0, atol=atol)
    for row, j in enumerate(blocks.landmark_ids):
        s = dataset.layout.landmark_slice(int(j))
        np.testing.assert_allclose(blocks.landmarks[row], cov[s, s], rtol=0, atol=atol)


def test_course_marginals_soft_heading_correct_hard_heading_wrong(nonlinear_course_file):
    dataset = load(nonlinear_course_file)
    x = solve(dataset).state
    cov = _dense_covariance(dataset, x)
    diag = np.array([cov[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] for i in range(dataset.n_poses)])
    soft = marginals(dataset, x)
    assert soft.poses.shape == (dataset.n_poses, 2, 2)
    assert soft.landmarks.shape == (dataset.n_landmarks, 2, 2)
    np.testing.assert_allclose(soft.poses, diag, rtol=0, atol=MARGINAL_ATOL)
    hard = marginals(dataset, x, heading_sigma=0.0)
    assert np.abs(hard.poses - diag).max() > 1e-3


def test_marginals_take_a_graph_already_built():
    rng = np.random.default_rng(48)
    dataset = tiny_dataset("bearing_range", rng, n_poses=8, n_landmarks=3)
    x = solve(dataset, GtsamConfig(prior="odom")).state
    built = build_graph(dataset, "odom")
    given = marginals(dataset, x, prior="odom", graph=built)
    own = marginals(dataset, x, prior="odom")
    np.testing.assert_allclose(given.poses, own.poses, rtol=1e-12, atol=0)
    np.testing.assert_allclose(given.landmarks, own.landmarks, rtol=1e-12, atol=0)
    assert built.graph.size() == built.n_measurement_factors + built.n_heading_factors


def test_marginals_reject_unknown_ids():
    dataset = random_linear_dataset(np.random.default_rng(47))
    with pytest.raises(ValueError, match="landmark id 99"):
        marginals(dataset, solve(dataset).state, landmark_ids=[99])


def test_factor_can_be_left_out():
    dataset = random_linear_dataset(np.random.default_rng(49))
    for optimizer in ("direct", "gn"):
        result = solve(dataset, GtsamConfig(optimizer=optimizer, factor=False))
        assert result.factor is None
        assert result.factor_nnz is None
        np.testing.assert_array_equal(
            result.state, solve(dataset, GtsamConfig(optimizer=optimizer)).state
        )
