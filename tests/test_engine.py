"""Unit tests of the comparison engine (`compare.agree`, `Tolerances`, config loading) on
synthetic results. These are not backend-vs-backend checks, so no test name here contains
the word that ``pytest -k`` uses to select those."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from compare import ConfigError, Tolerances, agree, assert_agreement, load_tolerances
from compare.config import find_pyproject, parse_overrides
from native.schema.dataset import Result, RunId

REPO = Path(__file__).resolve().parents[1]

N_POSES, N_LANDMARKS = 30, 12
COST = 57.25

EXACT = 1e-12
"""Figures that should be zero or equal up to rounding of O(10 m) coordinates."""


def _result(traj: np.ndarray, lms: np.ndarray, cost: float = COST, method: str = "ref") -> Result:
    return Result(
        run=RunId("native", method),
        model="linear",
        trajectory=traj,
        landmarks=lms,
        cost=cost,
    )


@pytest.fixture
def reference() -> Result:
    """A random-walk trajectory near the origin with landmarks around it."""
    rng = np.random.default_rng(5)
    traj = np.cumsum(rng.normal(0.0, 1.0, (N_POSES, 2)), axis=0)
    traj -= traj[0] - rng.normal(0.0, 1e-3, 2)  # pose 0 near the prior's origin
    lms = rng.uniform(-10.0, 10.0, (N_LANDMARKS, 2))
    return _result(traj, lms)


def _shifted(ref: Result, pose_delta=None, landmark_delta=None, cost=None) -> Result:
    traj = ref.trajectory + (0.0 if pose_delta is None else pose_delta)
    lms = ref.landmarks + (0.0 if landmark_delta is None else landmark_delta)
    return _result(traj, lms, ref.cost if cost is None else cost, method="other")


def _criterion(agreement, name):
    (c,) = [c for c in agreement.criteria if c.name == name]
    return c


def test_engine_identical_estimates_pass_with_zero_differences(reference):
    verdict = agree(_shifted(reference), reference)
    assert verdict.passed, verdict.pretty_str()
    values = [c.value for c in verdict.criteria]
    np.testing.assert_allclose(values, np.zeros(len(values)), atol=0.0)
    assert [c.name for c in verdict.criteria] == ["pose shape", "landmark shape", "offset", "cost"]


def test_engine_rigid_offset_is_reported_as_offset_not_shape(reference):
    offset = np.array([1e-6, -2e-7])
    moved = _shifted(reference, offset, offset)
    verdict = agree(moved, reference)
    assert verdict.passed, verdict.pretty_str()
    np.testing.assert_allclose(verdict.offset, offset, rtol=1e-6)
    np.testing.assert_allclose(verdict.translation, offset, rtol=1e-6)
    np.testing.assert_allclose(_criterion(verdict, "offset").value, np.hypot(*offset), rtol=1e-6)
    np.testing.assert_allclose(_criterion(verdict, "pose shape").value, 0.0, atol=EXACT)
    np.testing.assert_allclose(_criterion(verdict, "landmark shape").value, 0.0, atol=EXACT)
    np.testing.assert_allclose(verdict.poses.max_abs, np.hypot(*offset), rtol=1e-6)

    strict = agree(moved, reference, Tolerances(offset_abs=1e-7))
    assert [c.name for c in strict.failed] == ["offset"], strict.pretty_str()


def test_engine_single_moved_landmark_fails_with_its_index(reference):
    j, step = 7, np.array([3e-4, -4e-4])  # 5e-4 m
    delta = np.zeros((N_LANDMARKS, 2))
    delta[j] = step
    verdict = agree(_shifted(reference, landmark_delta=delta), reference)
    assert not verdict.passed
    shape = _criterion(verdict, "landmark shape")
    assert not shape.passed
    np.testing.assert_allclose(shape.value, 5e-4, rtol=1e-9)
    assert verdict.landmark_shape.worst_index == j
    assert verdict.landmarks.worst_index == j
    assert f"landmark {j} of {N_LANDMARKS}" in shape.detail
    assert _criterion(verdict, "pose shape").passed
    assert _criterion(verdict, "offset").passed  # pose 0 did not move: not a gauge change
    np.testing.assert_allclose(verdict.translation, step / (N_POSES + N_LANDMARKS), rtol=1e-6)


def test_engine_moved_pose_zero_is_seen_by_every_shape_difference(reference):
    """Shape is measured from each estimate's own pose 0, so moving only r0 is a shape change."""
    delta = np.zeros((N_POSES, 2))
    delta[0] = [0.0, 1e-3]
    verdict = agree(_shifted(reference, pose_delta=delta), reference)
    np.testing.assert_allclose(verdict.landmark_shape.max_abs, 1e-3, rtol=1e-9)
    np.testing.assert_allclose(verdict.landmark_shape.rms, 1e-3, rtol=1e-9)
    np.testing.assert_allclose(verdict.offset, [0.0, 1e-3], rtol=1e-9)
    assert not _criterion(verdict, "landmark shape").passed


def test_engine_cost_mismatch_fails_only_the_cost(reference):
    verdict = agree(_shifted(reference, cost=COST * (1 + 1e-6)), reference)
    assert [c.name for c in verdict.failed] == ["cost"]
    np.testing.assert_allclose(_criterion(verdict, "cost").value, 1e-6, rtol=1e-5)


def test_engine_tiny_costs_compare_absolutely(reference):
    """Noise-free data ends at a cost of ~1e-20; doubling it is not a disagreement."""
    a = _shifted(reference, cost=1e-20)
    b = _shifted(reference, cost=2e-20)
    verdict = agree(a, b)
    assert verdict.passed, verdict.pretty_str()
    np.testing.assert_allclose(_criterion(verdict, "cost").value, 1e-20, rtol=1e-9)


def test_engine_shape_tolerance_grows_with_the_map(reference):
    tol = Tolerances(shape_abs=1e-9, shape_rel=1e-8)
    verdict = agree(_shifted(reference), reference, tol)
    extent = np.linalg.norm(
        np.concatenate([reference.trajectory, reference.landmarks]) - reference.trajectory[0],
        axis=1,
    ).max()
    np.testing.assert_allclose(verdict.extent, extent, rtol=1e-12)
    np.testing.assert_allclose(
        _criterion(verdict, "pose shape").tolerance, 1e-9 + 1e-8 * extent, rtol=1e-12
    )


def test_engine_nan_estimate_fails_and_points_at_it(reference):
    delta = np.zeros((N_POSES, 2))
    delta[4] = np.nan
    verdict = agree(_shifted(reference, pose_delta=delta), reference)
    assert not _criterion(verdict, "pose shape").passed
    assert verdict.pose_shape.worst_index == 4
    assert "nan" in verdict.pretty_str()


def test_engine_assert_raises_with_the_numbers_in_the_table(reference):
    delta = np.zeros((N_LANDMARKS, 2))
    delta[3] = [2.5e-3, 0.0]
    moved = _shifted(reference, landmark_delta=delta)
    with pytest.raises(AssertionError) as info:
        assert_agreement(moved, reference)
    text = str(info.value)
    assert "native:other vs native:ref: DISAGREE (1 failed)" in text
    assert "landmark shape" in text
    assert "FAIL" in text
    assert "2.50e-03 m" in text
    assert "landmark 3 of 12" in text
    shape_tol = Tolerances().shape_tolerance(agree(moved, reference).extent)
    assert f"{shape_tol:.2e} m" in text  # the tolerance column


def test_engine_assert_returns_the_verdict_on_success(reference):
    verdict = assert_agreement(_shifted(reference), reference)
    assert verdict.passed
    assert "AGREE" in verdict.pretty_str()


def test_engine_refuses_results_of_different_problems(reference):
    shorter = _result(reference.trajectory[:-1], reference.landmarks)
    with pytest.raises(ValueError, match="not the same problem"):
        agree(shorter, reference)
    other_model = Result(
        run=RunId("gtsam", "multifrontal_cholesky", "gn", "colamd"),
        model="bearing_range",
        trajectory=reference.trajectory,
        landmarks=reference.landmarks,
        cost=COST,
    )
    with pytest.raises(ValueError, match="bearing_range"):
        agree(other_model, reference)


def test_engine_does_not_modify_its_inputs(reference):
    moved = _shifted(reference, landmark_delta=np.full((N_LANDMARKS, 2), 1e-3))
    before = (reference.state.copy(), moved.state.copy())
    agree(moved, reference)
    np.testing.assert_array_equal(reference.state, before[0])
    np.testing.assert_array_equal(moved.state, before[1])


def test_engine_json_holds_the_table_figures(reference):
    delta = np.zeros((N_LANDMARKS, 2))
    delta[2] = [0.0, 1e-3]
    verdict = agree(_shifted(reference, landmark_delta=delta), reference)
    data = json.loads(json.dumps(verdict.to_json_dict()))
    assert data["passed"] is False
    assert data["landmark_shape"]["worst_index"] == 2
    for row, c in zip(data["criteria"], verdict.criteria, strict=True):
        assert row["name"] == c.name
        assert row["passed"] == c.passed
        np.testing.assert_allclose(row["value"], c.value, rtol=0.0)
        assert f"{row['value']:.2e}" in verdict.pretty_str()
    assert data["tolerances"] == Tolerances().to_json_dict()


# --------------------------------------------------------------------------------------
# Tolerances and configuration
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [-1e-9, float("nan"), float("inf")])
def test_engine_tolerances_reject_bad_values(bad):
    with pytest.raises(ValueError, match="shape_abs must be finite"):
        Tolerances(shape_abs=bad)


def test_engine_tolerances_reject_unknown_override():
    with pytest.raises(ValueError, match="unknown tolerance shape_ab;"):
        Tolerances().with_overrides({"shape_ab": 1.0})


def _write(path: Path, text: str) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    (path / "pyproject.toml").write_text(text)
    return path


def test_engine_config_reads_nearest_pyproject_and_overrides_win(tmp_path):
    _write(tmp_path, "[tool.slam-xcheck.tolerances]\nshape_abs = 1.0\n")
    inner = _write(
        tmp_path / "proj",
        "[project]\nname = 'x'\n\n[tool.slam-xcheck.tolerances]\nshape_abs = 2e-6\ncost_rel = 0\n",
    )
    deep = inner / "src" / "pkg"
    deep.mkdir(parents=True)
    assert find_pyproject(deep) == (inner / "pyproject.toml").resolve()

    tol = load_tolerances(deep)
    assert tol == Tolerances(shape_abs=2e-6, cost_rel=0.0)
    tol = load_tolerances(deep, overrides={"shape_abs": 3e-6, "offset_abs": 1e-4})
    assert tol == Tolerances(shape_abs=3e-6, offset_abs=1e-4, cost_rel=0.0)


def test_engine_config_inline_table_form(tmp_path):
    _write(
        tmp_path, "[tool.slam-xcheck]\ntolerances = { offset_abs = 1e-4, marginal_rel = 1e-5 }\n"
    )
    assert load_tolerances(tmp_path) == Tolerances(offset_abs=1e-4, marginal_rel=1e-5)


def test_engine_config_without_section_gives_defaults(tmp_path):
    _write(tmp_path, "[project]\nname = 'homework'\n")
    assert load_tolerances(tmp_path) == Tolerances()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[tool.slam-xcheck.tolerances]\nshape_ab = 1e-7\n", "unknown tolerance shape_ab;"),
        ("[tool.slam-xcheck]\ntolerance = { shape_abs = 1e-7 }\n", "unknown key tolerance in"),
        ("[tool.slam-xcheck.tolerances]\nshape_abs = '1e-7'\n", "shape_abs must be a number"),
        ("[tool.slam-xcheck.tolerances]\nshape_abs = -1.0\n", "shape_abs must be finite"),
        ("[tool.slam-xcheck]\ntolerances = 3\n", "tolerances must be a table"),
        ("[tool.slam-xcheck\n", "invalid TOML"),
    ],
    ids=["unknown-tolerance", "unknown-key", "string-value", "negative", "not-a-table", "bad-toml"],
)
def test_engine_config_errors_are_one_line(tmp_path, text, message):
    _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_tolerances(tmp_path)
    assert message in str(info.value)
    assert "\n" not in str(info.value)
    assert str(tmp_path / "pyproject.toml") in str(info.value)


def test_engine_config_unknown_override_names_the_option(tmp_path):
    _write(tmp_path, "")
    with pytest.raises(ConfigError, match=r"^--tol: unknown tolerance bogus;"):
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
    assert isinstance(load_tolerances(REPO), Tolerances)
