"""Unit tests of the agreement rule (`compare.agree`, `compare.Judge`, `compare.optimality`)
on a small linear problem whose optimum is known exactly, and of `Tolerances` and config
loading. These are not backend-vs-backend checks, so no test name here contains the word that
``pytest -k`` uses to select those."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse.linalg
from helpers import tiny_dataset

from compare import (
    ConfigError,
    Judge,
    Tolerances,
    agree,
    assert_agreement,
    course_problem,
    load_tolerances,
)
from compare.checks.optimality import GAMMA, optimality
from compare.config import find_pyproject, parse_overrides
from compare.problem import Estimate
from native.course.linearization import linearize
from native.course.noise import sqrt_information
from native.schema.dataset import Result, RunId

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def problem_and_optimum():
    """A tiny linear course dataset, its problem, and its optimum (a sparse least-squares solve
    to full precision: the linear model's optimum is one solve from anywhere)."""
    dataset = tiny_dataset("linear", np.random.default_rng(11), n_poses=12, n_landmarks=5)
    problem = course_problem(dataset)
    x0 = np.zeros(dataset.n_cols)
    A, b = linearize(dataset, x0)
    x = scipy.sparse.linalg.spsolve((A.T @ A).tocsc(), A.T @ b)
    return dataset, problem, _result(dataset, x, "native:optimum")


def _result(dataset, x, label="native:a", cost=None, converged=True) -> Result:
    traj, lms = dataset.layout.split(x)
    backend, method = label.split(":")
    if cost is None:
        _, r = linearize(dataset, x)
        cost = float(r @ r)
    return Result(RunId(backend, method), dataset.model, traj, lms, cost, converged=converged)


def _row(verdict, name):
    (c,) = [c for c in verdict.criteria if c.name == name]
    return c


def test_engine_the_optimum_agrees_with_itself_with_zero_separation(problem_and_optimum):
    _dataset, problem, opt = problem_and_optimum
    verdict = agree(opt, opt, problem)
    print(verdict.pretty_str())
    assert verdict.passed
    assert _row(verdict, "separation").value == 0.0
    assert _row(verdict, "optimality").value <= _row(verdict, "optimality").tolerance
    assert _row(verdict, "optimality").tolerance > 0.0


def test_engine_decrement_is_the_whitened_distance_to_the_optimum(problem_and_optimum):
    """Linear least squares: one Gauss-Newton step lands on the optimum, so the decrement at
    x is ||A (x - x*)|| exactly (up to rounding), and the separation of x from x* too."""
    dataset, problem, opt = problem_and_optimum
    rng = np.random.default_rng(3)
    d = rng.normal(0.0, 1e-3, dataset.n_cols)
    moved = _result(dataset, opt.state + d, "native:moved")
    A, _ = linearize(dataset, opt.state)
    expected = float(np.linalg.norm(A @ d))
    lam = optimality(problem, Estimate.of(moved)).decrement
    s = agree(moved, opt, problem).separation
    print(f"||A d|| {expected:.6e}, decrement {lam:.6e}, separation {s:.6e}")
    np.testing.assert_allclose([lam, s], expected, rtol=1e-9)


def test_engine_resolution_is_the_floating_point_bound(problem_and_optimum):
    """tau² = 2 sum |r_i| rho_i + eps_r² + gamma_m chi2 with rho = gamma (|b| + |A||x| +
    |W||z|), the measurements' whitened magnitudes from the dataset's own covariances."""
    dataset, problem, opt = problem_and_optimum
    A, b = linearize(dataset, opt.state)
    w_odom = np.abs(sqrt_information(dataset.sigma_odom))
    w_obs = np.abs(sqrt_information(dataset.sigma_landmark))
    odom = (np.abs(dataset.odom) @ w_odom.T).ravel()
    obs = (np.abs(dataset.measurements) @ w_obs.T).ravel()
    measured = np.concatenate([np.zeros(2), odom, obs])
    rho = GAMMA * (np.abs(b) + abs(A) @ np.abs(opt.state) + measured)
    m = b.size
    gamma_m = m * 2.0**-53 / (1 - m * 2.0**-53)
    expected = 2 * np.abs(b) @ rho + rho @ rho + gamma_m * (b @ b)
    got = optimality(problem, Estimate.of(opt))
    np.testing.assert_allclose(got.chi2_rounding, expected, rtol=1e-12)
    np.testing.assert_allclose(got.resolution, np.sqrt(expected), rtol=1e-12)


def test_engine_an_estimate_off_the_optimum_fails_optimality_and_names_itself(
    problem_and_optimum,
):
    dataset, problem, opt = problem_and_optimum
    x = opt.state.copy()
    j = dataset.layout.landmark_slice(3)
    x[j] += 1e-4  # one landmark moved 0.1 mm
    moved = _result(dataset, x, "native:moved")
    verdict = agree(moved, opt, problem)
    print(verdict.pretty_str())
    assert not verdict.passed
    # the separation is the judged side's own distance from the optimum: explained; the
    # verdict is its decrement
    assert [c.name for c in verdict.failed] == ["optimality"]
    assert verdict.landmark_shape.worst_index == 3
    with pytest.raises(AssertionError, match="optimality"):
        assert_agreement(moved, opt, problem)


def test_engine_rigid_offset_is_weighed_by_the_prior_only(problem_and_optimum):
    """Every factor but the unit prior sees differences only: a rigid shift t of the whole
    map is ||t|| / 1 m (the prior's sigma) standard deviations, and shape stays 0."""
    dataset, problem, opt = problem_and_optimum
    t = np.array([3e-5, -4e-5])
    traj, lms = dataset.layout.split(opt.state)
    shifted = _result(dataset, dataset.layout.join(traj + t, lms + t), "native:shifted")
    verdict = agree(shifted, opt, problem)
    np.testing.assert_allclose(verdict.separation, 5e-5, rtol=1e-6)
    assert verdict.pose_shape.max_abs <= 1e-12
    np.testing.assert_allclose(np.hypot(*verdict.offset), 5e-5, rtol=1e-9)


def test_engine_a_reference_off_the_optimum_is_named_not_failed(problem_and_optimum):
    """The judged side is optimal, the reference is ~20 tau short and converged by its own
    rule: the reference is named (with its figure) and the pair agrees; a judged side just as
    far off fails; an unconverged reference is not named."""
    dataset, problem, opt = problem_and_optimum
    tau = optimality(problem, Estimate.of(opt)).resolution
    A, _ = linearize(dataset, opt.state)
    d = np.random.default_rng(8).normal(size=dataset.n_cols)
    d *= 20 * tau / np.linalg.norm(A @ d)
    off = _result(dataset, opt.state + d, "gtsam:short")
    verdict = agree(opt, off, problem)
    print(verdict.pretty_str())
    assert verdict.passed
    assert [c.name for c in verdict.named] == ["reference optimality"]
    assert "gtsam:short is not at the exact optimum" in _row(verdict, "reference optimality").detail
    assert not agree(off, opt, problem).passed
    unconverged = replace(off, converged=False)
    assert not agree(opt, unconverged, problem).passed


def test_engine_a_reference_a_standard_deviation_off_is_not_named(problem_and_optimum):
    """Named only below one standard deviation: a converged reference 1.5 σ from the optimum
    is material to the data, and the pair disagrees with the reference named as the cause."""
    dataset, problem, opt = problem_and_optimum
    A, _ = linearize(dataset, opt.state)
    d = np.random.default_rng(8).normal(size=dataset.n_cols)
    far = _result(dataset, opt.state + d * 1.5 / np.linalg.norm(A @ d), "gtsam:far")
    verdict = agree(opt, far, problem)
    print(verdict.pretty_str())
    assert [c.name for c in verdict.failed] == ["reference optimality"]
    assert "material to the data" in _row(verdict, "reference optimality").detail
    near = _result(dataset, opt.state + d * 0.5 / np.linalg.norm(A @ d), "gtsam:near")
    assert agree(opt, near, problem).passed


def test_engine_a_lower_chi2_is_required_before_the_reference_is_named(problem_and_optimum):
    """If the judged side were optimal in a wrong exact cost, the reference would look short
    but hold the lower chi2: never named then."""
    dataset, problem, opt = problem_and_optimum
    judge = Judge(problem)
    tau = judge.optimality(opt).resolution
    A, _ = linearize(dataset, opt.state)
    d = np.random.default_rng(9).normal(size=dataset.n_cols)
    d *= 20 * tau / np.linalg.norm(A @ d)
    off = _result(dataset, opt.state + d, "gtsam:short")
    # the judged side claims optimality (its decrement is computed, not claimed), so swap:
    # the reference is the optimum, the judged side is off: fails, and the reference is ok.
    verdict = judge.agree(off, opt)
    assert _row(verdict, "reference optimality").result == "ok"
    assert _row(verdict, "optimality").result == "FAIL"


def test_engine_a_reported_cost_of_another_problem_fails(problem_and_optimum):
    dataset, problem, opt = problem_and_optimum
    other = _result(dataset, opt.state, "native:weighted", cost=opt.cost * (1 + 1e-6))
    verdict = agree(other, opt, problem)
    assert [c.name for c in verdict.failed] == ["reported cost"]


def test_engine_nan_estimate_fails(problem_and_optimum):
    dataset, problem, opt = problem_and_optimum
    x = opt.state.copy()
    x[5] = np.nan
    verdict = agree(_result(dataset, x, "native:nan", cost=np.nan), opt, problem)
    assert not verdict.passed
    assert "optimality" in {c.name for c in verdict.failed}


def test_engine_refuses_estimates_of_another_problem(problem_and_optimum):
    _dataset, problem, opt = problem_and_optimum
    short = Result(RunId("native", "x"), "linear", opt.trajectory[:-1], opt.landmarks, 1.0)
    with pytest.raises(ValueError, match="not the same problem") as info:
        agree(short, opt, problem)
    assert "\n" not in str(info.value)


def test_engine_does_not_modify_its_inputs(problem_and_optimum):
    _dataset, problem, opt = problem_and_optimum
    before = (opt.trajectory.copy(), opt.landmarks.copy())
    agree(opt, opt, problem)
    np.testing.assert_array_equal(opt.trajectory, before[0])
    np.testing.assert_array_equal(opt.landmarks, before[1])


def test_engine_json_holds_the_table_figures(problem_and_optimum):
    _dataset, problem, opt = problem_and_optimum
    verdict = agree(opt, opt, problem)
    data = json.loads(json.dumps(verdict.to_json_dict()))
    assert data["passed"] is True
    names = [c["name"] for c in data["criteria"]]
    assert names[:5] == [
        "optimality",
        "reference optimality",
        "separation",
        "cost",
        "reported cost",
    ]
    assert {c["result"] for c in data["criteria"][5:]} == {"info"}
    assert data["optimality_a"]["resolution"] == pytest.approx(verdict.optimality_a.resolution)


# --------------------------------------------------------------------------------------
# Tolerances and configuration: nothing left to override
# --------------------------------------------------------------------------------------


def test_engine_tolerances_have_nothing_to_override():
    assert Tolerances.names() == ()
    assert Tolerances().with_overrides({}) == Tolerances()
    with pytest.raises(ValueError, match="unknown tolerance shape_abs: every tolerance is derived"):
        Tolerances().with_overrides({"shape_abs": 1.0})


def _write(path: Path, text: str) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    (path / "pyproject.toml").write_text(text)
    return path


def test_engine_config_reads_the_nearest_pyproject_and_refuses_its_old_keys(tmp_path):
    _write(tmp_path, "[project]\nname = 'outer'\n")
    inner = _write(
        tmp_path / "proj",
        "[project]\nname = 'x'\n\n[tool.slam-xcheck.tolerances]\nshape_abs = 2e-6\n",
    )
    deep = inner / "src" / "pkg"
    deep.mkdir(parents=True)
    assert find_pyproject(deep) == (inner / "pyproject.toml").resolve()
    with pytest.raises(ConfigError) as info:
        load_tolerances(deep)
    message = str(info.value)
    assert "unknown tolerance shape_abs: every tolerance is derived" in message
    assert str(inner / "pyproject.toml") in message
    assert "\n" not in message


def test_engine_config_without_section_gives_defaults(tmp_path):
    _write(tmp_path, "[project]\nname = 'homework'\n")
    assert load_tolerances(tmp_path) == Tolerances()
    _write(tmp_path, "[tool.slam-xcheck.tolerances]\n")
    assert load_tolerances(tmp_path) == Tolerances()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[tool.slam-xcheck.tolerances]\nmarginal_rel = 1e-7\n", "unknown tolerance marginal_rel"),
        ("[tool.slam-xcheck]\ntolerance = { shape_abs = 1e-7 }\n", "unknown key tolerance in"),
        ("[tool.slam-xcheck]\ntolerances = 3\n", "tolerances must be a table"),
        ("[tool.slam-xcheck\n", "invalid TOML"),
    ],
    ids=["old-tolerance", "unknown-key", "not-a-table", "bad-toml"],
)
def test_engine_config_errors_are_one_line(tmp_path, text, message):
    _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_tolerances(tmp_path)
    assert message in str(info.value)
    assert "\n" not in str(info.value)
    assert str(tmp_path / "pyproject.toml") in str(info.value)


def test_engine_config_an_override_names_the_option(tmp_path):
    _write(tmp_path, "")
    with pytest.raises(ConfigError, match=r"^--tol: unknown tolerance bogus: every tolerance"):
        load_tolerances(tmp_path, overrides={"bogus": 1.0})


def test_engine_parse_overrides():
    assert parse_overrides(["shape_abs=1e-6", " cost_rel = 0.5"]) == {
        "shape_abs": 1e-6,
        "cost_rel": 0.5,
    }
    with pytest.raises(ConfigError, match="expected NAME=VALUE"):
        parse_overrides(["shape_abs"])
    with pytest.raises(ConfigError, match="'tiny' is not a number"):
        parse_overrides(["shape_abs=tiny"])


def test_engine_repository_pyproject_section_parses():
    assert find_pyproject(REPO) == REPO / "pyproject.toml"
    assert load_tolerances(REPO) == Tolerances()
