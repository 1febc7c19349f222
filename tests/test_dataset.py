"""The dataset schema: loading, one test per bad-input class, model resolution, the state
layout and the shared result type."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse
from conftest import COURSE_FILES, DATA_DIR
from helpers import npz_arrays, tiny_dataset, write_npz

from native.schema.dataset import (
    INDEX_TOLERANCE,
    REQUIRED_KEYS,
    Dataset,
    DatasetError,
    IterationRecord,
    Result,
    RunId,
    StateLayout,
    from_arrays,
    load,
    resolve_model,
    save,
)

COURSE_SIZES = {
    "2d_linear": (1000, 100, 52566),
    "2d_linear_loop": (200, 200, 4072),
    "2d_nonlinear": (100, 15, 766),
}
"""(n_poses, n_landmarks, n_observations) of each course file."""


@pytest.fixture
def arrays() -> dict[str, np.ndarray]:
    """A valid small dataset in the course schema (writable copies), ``model`` 'linear'.

    Its second measurement column is positive, so it also validates as bearing-range.
    """
    d = tiny_dataset("linear", np.random.default_rng(0), n_poses=6, n_landmarks=3)
    out = npz_arrays(d)
    out["observations"][:, 3] = np.abs(out["observations"][:, 3]) + 0.1
    return out


def _load_error(path: Path, **kwargs) -> str:
    """The one-line message of the `DatasetError` that loading ``path`` raises."""
    with pytest.raises(DatasetError) as info:
        load(path, **kwargs)
    message = str(info.value)
    assert "\n" not in message, message
    assert message.startswith(f"{path}: "), message
    return message


def _write(tmp_path: Path, arrays: dict[str, np.ndarray], name: str = "bad.npz") -> Path:
    return write_npz(tmp_path / name, arrays)


# --------------------------------------------------------------------------------------
# Valid files
# --------------------------------------------------------------------------------------


def test_save_load_round_trip(tmp_path: Path) -> None:
    d = tiny_dataset("bearing_range", np.random.default_rng(1))
    loaded = load(save(d, tmp_path / "walk.npz"))
    assert (loaded.name, loaded.model, loaded.model_source) == ("walk", "bearing_range", "file")
    assert loaded.path == tmp_path / "walk.npz"
    for key, value in d.to_npz_dict().items():
        np.testing.assert_array_equal(loaded.to_npz_dict()[key], value, err_msg=key)
    np.testing.assert_array_equal(loaded.observations, d.observations)
    assert loaded.pose_idx.dtype == loaded.landmark_idx.dtype == np.int64


def test_dataset_arrays_are_read_only_copies(arrays: dict[str, np.ndarray]) -> None:
    d = from_arrays(arrays, "linear")
    for name in ("gt_traj", "gt_landmarks", "odom", "pose_idx", "landmark_idx", "measurements"):
        assert not getattr(d, name).flags.writeable, name
    before = d.odom.copy()
    arrays["odom"][:] = 99.0  # the caller's arrays are not shared
    np.testing.assert_array_equal(d.odom, before)


def test_dataset_sizes_and_layout(arrays: dict[str, np.ndarray]) -> None:
    d = from_arrays(arrays, "linear", name="tiny")
    n_obs = arrays["observations"].shape[0]
    assert (d.n_poses, d.n_landmarks, d.n_observations, d.n_odometry) == (6, 3, n_obs, 5)
    assert d.n_rows == 2 * 5 + 2 + 2 * n_obs
    assert d.n_cols == 2 * (6 + 3)
    assert d.layout == StateLayout(6, 3)
    np.testing.assert_array_equal(
        d.gt_state, np.concatenate([d.gt_traj.ravel(), d.gt_landmarks.ravel()])
    )
    assert d.summary().startswith("tiny: linear, 6 poses, 3 landmarks")


def test_unknown_extra_keys_are_tolerated(tmp_path: Path, arrays: dict[str, np.ndarray]) -> None:
    arrays["notes"] = np.array("made by hand")
    arrays["extra_matrix"] = np.ones((3, 7))
    d = load(_write(tmp_path, arrays, "extra.npz"))
    assert d.n_poses == 6


def test_matlab_meta_keys_are_tolerated(tmp_path: Path, arrays: dict[str, np.ndarray]) -> None:
    arrays["__header__"] = np.array(b"MATLAB 5.0 MAT-file, Platform: GLNXA64")
    arrays["__version__"] = np.array("1.0")
    arrays["__globals__"] = np.array([], dtype=float)
    assert load(_write(tmp_path, arrays, "matlab.npz")).n_landmarks == 3


def test_course_files_load(course_file: Path) -> None:
    d = load(course_file)
    assert (d.n_poses, d.n_landmarks, d.n_observations) == COURSE_SIZES[course_file.stem]
    assert d.model_source == "filename"
    assert d.model == ("bearing_range" if "nonlinear" in course_file.stem else "linear")
    assert d.name == course_file.stem
    np.testing.assert_array_equal(d.landmark_ids, np.arange(d.n_landmarks))
    assert set(COURSE_SIZES) == set(COURSE_FILES)


def test_course_bearings_are_not_wrapped(nonlinear_course_file: Path) -> None:
    d = load(nonlinear_course_file)
    assert np.count_nonzero(d.measurements[:, 0] < -np.pi) > 0  # kept as measured


def test_index_within_tolerance_is_accepted(arrays: dict[str, np.ndarray]) -> None:
    arrays["observations"][0, 0] += 0.1 * INDEX_TOLERANCE
    d = from_arrays(arrays, "linear")
    assert d.pose_idx[0] == round(arrays["observations"][0, 0])


# --------------------------------------------------------------------------------------
# One test per bad-input class
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("key", REQUIRED_KEYS)
def test_missing_key(tmp_path: Path, arrays: dict[str, np.ndarray], key: str) -> None:
    del arrays[key]
    assert f"missing key {key!r}" in _load_error(_write(tmp_path, arrays))


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("gt_traj", np.zeros(12), "(12,), expected (n, 2)"),
        ("gt_landmarks", np.zeros((3, 3)), "(3, 3), expected (n, 2)"),
        ("odom", np.zeros((5, 2, 1)), "(5, 2, 1), expected (n, 2)"),
        ("observations", np.zeros((4, 5)), "(4, 5), expected (n, 4)"),
        ("sigma_odom", np.eye(3), "(3, 3), expected (2, 2)"),
        ("sigma_landmark", np.array(0.01), "(), expected (2, 2)"),
    ],
)
def test_wrong_shape(tmp_path: Path, arrays, key: str, value: np.ndarray, expected: str) -> None:
    arrays[key] = value
    message = _load_error(_write(tmp_path, arrays))
    assert f"key {key!r} has shape {expected}" in message


def test_non_numeric_array(tmp_path: Path, arrays: dict[str, np.ndarray]) -> None:
    arrays["odom"] = np.array([["a", "b"]] * 5)
    assert "key 'odom' must be numeric" in _load_error(_write(tmp_path, arrays))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize(
    ("key", "index"),
    [("gt_traj", (2, 1)), ("odom", (0, 0)), ("observations", (3, 2)), ("sigma_odom", (1, 1))],
)
def test_non_finite_value(tmp_path: Path, arrays, key: str, index: tuple, bad: float) -> None:
    arrays[key][index] = bad
    message = _load_error(_write(tmp_path, arrays))
    assert f"key {key!r} has a non-finite value at index {index}" in message


@pytest.mark.parametrize(
    ("column", "value", "expected"),
    [
        (0, -1.0, "pose index -1 in row 2 is out of range [0, 6)"),
        (1, -2.0, "landmark index -2 in row 2 is out of range [0, 3)"),
        (0, 6.0, "pose index 6 in row 2 is out of range [0, 6)"),
        (1, 3.0, "landmark index 3 in row 2 is out of range [0, 3)"),
        (1, 1e300, "landmark index 1e+300 in row 2 is out of range [0, 3)"),  # not 301 digits
        (0, 1.5, "pose index in row 2 is 1.5, not an integer"),
        (1, 0.999, "landmark index in row 2 is 0.999, not an integer"),
    ],
)
def test_bad_index(tmp_path: Path, arrays, column: int, value: float, expected: str) -> None:
    arrays["observations"][2, column] = value
    # Keep every landmark observed, so that the bad index is the only problem.
    arrays["observations"] = np.vstack(
        [arrays["observations"], [[0, 0, 1, 1], [0, 1, 1, 1], [0, 2, 1, 1]]]
    )
    message = _load_error(_write(tmp_path, arrays))
    assert f"key 'observations': {expected}" in message


@pytest.mark.parametrize("rows", [4, 6, 0])
def test_odometry_length(tmp_path: Path, arrays: dict[str, np.ndarray], rows: int) -> None:
    arrays["odom"] = np.zeros((rows, 2))
    message = _load_error(_write(tmp_path, arrays))
    assert f"key 'odom' has {rows} rows, expected n_poses - 1 = 5" in message


@pytest.mark.parametrize("key", ["sigma_odom", "sigma_landmark"])
def test_covariance_not_symmetric(tmp_path: Path, arrays: dict[str, np.ndarray], key: str) -> None:
    arrays[key] = np.array([[0.01, 0.002], [0.001, 0.01]])
    assert f"key {key!r} is not symmetric" in _load_error(_write(tmp_path, arrays))


@pytest.mark.parametrize(
    "sigma",
    [
        [[0.01, 0.02], [0.02, 0.01]],  # indefinite
        [[0.01, 0.01], [0.01, 0.01]],  # singular
        [[-0.01, 0.0], [0.0, -0.02]],  # negative definite
    ],
)
@pytest.mark.parametrize("key", ["sigma_odom", "sigma_landmark"])
def test_covariance_not_positive_definite(tmp_path: Path, arrays, key: str, sigma) -> None:
    arrays[key] = np.array(sigma)
    assert f"key {key!r} is not positive definite" in _load_error(_write(tmp_path, arrays))


def test_empty_observation_table(tmp_path: Path, arrays: dict[str, np.ndarray]) -> None:
    arrays["observations"] = np.zeros((0, 4))
    assert "key 'observations' is empty" in _load_error(_write(tmp_path, arrays))


def test_empty_trajectory(tmp_path: Path, arrays: dict[str, np.ndarray]) -> None:
    arrays["gt_traj"] = np.zeros((0, 2))
    arrays["odom"] = np.zeros((0, 2))
    assert "key 'gt_traj' is empty" in _load_error(_write(tmp_path, arrays))


def test_non_positive_range_for_bearing_range(tmp_path: Path) -> None:
    arrays = npz_arrays(tiny_dataset("bearing_range", np.random.default_rng(2)))
    arrays["observations"][4, 3] = 0.0
    message = _load_error(_write(tmp_path, arrays))
    assert "key 'observations': range 0.0 in row 4 is not positive" in message


def test_text_file_is_not_an_npz(tmp_path: Path) -> None:
    path = tmp_path / "notes.npz"
    path.write_text("gt_traj, odom\n0, 0\n")
    assert "not an .npz file (no zip signature)" in _load_error(path, model="linear")


def test_truncated_npz(tmp_path: Path) -> None:
    whole = (DATA_DIR / "sim_linear.npz").read_bytes()
    path = tmp_path / "half.npz"
    path.write_bytes(whole[: len(whole) // 2])
    assert "not a readable .npz file" in _load_error(path)


def test_corrupted_npz_member(tmp_path: Path) -> None:
    whole = bytearray((DATA_DIR / "sim_linear.npz").read_bytes())
    whole[len(whole) // 3] ^= 0xFF  # inside the largest member, 'observations'
    path = tmp_path / "corrupt.npz"
    path.write_bytes(bytes(whole))
    message = _load_error(path)
    assert "key 'observations' is unreadable" in message
    assert "CRC" in message


def test_bare_npy_file(tmp_path: Path) -> None:
    path = tmp_path / "traj.npy"
    np.save(path, np.zeros((5, 2)))
    assert "a single .npy array, expected an .npz archive" in _load_error(path, model="linear")


def test_missing_file_and_directory(tmp_path: Path) -> None:
    assert "no such file" in _load_error(tmp_path / "absent.npz")
    assert "is a directory" in _load_error(tmp_path)


_UNPICKLED: list[str] = []


def _record_unpickling(tag: str) -> str:
    _UNPICKLED.append(tag)
    return tag


class _Canary:
    """Records it if it is ever unpickled: loading must refuse object arrays before that."""

    def __reduce__(self):
        return (_record_unpickling, ("unpickled",))


@pytest.mark.parametrize("key", ["odom", "observations", "extra_key"])
def test_object_arrays_are_refused_never_unpickled(tmp_path: Path, arrays, key: str) -> None:
    canary = np.empty(1, dtype=object)
    canary[0] = _Canary()
    pickle.loads(pickle.dumps(canary))  # the canary works: unpickling it leaves a trace
    assert _UNPICKLED == ["unpickled"]
    _UNPICKLED.clear()
    arrays[key] = canary
    message = _load_error(_write(tmp_path, arrays))
    assert f"key {key!r} holds Python objects" in message
    assert _UNPICKLED == []


def test_object_npy_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "objects.npy"
    with path.open("wb") as f:  # an object-dtype header; no pickle is ever written or read
        np.lib.format.write_array_header_1_0(
            f, {"descr": "|O", "fortran_order": False, "shape": (1,)}
        )
        f.write(b"not a pickle")
    assert "a single .npy array" in _load_error(path, model="linear")


def test_object_array_in_memory_is_refused(arrays: dict[str, np.ndarray]) -> None:
    arrays["odom"] = arrays["odom"].astype(object)
    with pytest.raises(DatasetError, match="key 'odom' holds Python objects"):
        from_arrays(arrays, "linear")


# --------------------------------------------------------------------------------------
# Unobserved landmarks
# --------------------------------------------------------------------------------------


def _without_landmarks(arrays: dict[str, np.ndarray], unseen: list[int]) -> dict[str, np.ndarray]:
    """``arrays`` with extra landmarks at ``unseen`` positions that no observation sees."""
    gt = arrays["gt_landmarks"]
    n_total = gt.shape[0] + len(unseen)
    seen = [j for j in range(n_total) if j not in unseen]
    new_gt = np.zeros((n_total, 2))
    new_gt[seen] = gt
    new_gt[unseen] = 100.0 + np.arange(len(unseen))[:, None]
    obs = arrays["observations"].copy()
    obs[:, 1] = np.asarray(seen, dtype=float)[obs[:, 1].astype(int)]
    return {**arrays, "gt_landmarks": new_gt, "observations": obs}


def test_unobserved_landmarks_are_an_error(tmp_path: Path, arrays: dict[str, np.ndarray]) -> None:
    path = _write(tmp_path, _without_landmarks(arrays, [0, 3]))
    message = _load_error(path)
    assert "2 landmark(s) never observed (indices 0, 3)" in message
    assert "--drop-unobserved" in message


def test_many_unobserved_landmarks_are_listed_briefly(tmp_path: Path, arrays) -> None:
    path = _write(tmp_path, _without_landmarks(arrays, list(range(3, 15))))
    assert "12 landmark(s) never observed (indices 3, 4, 5, 6, 7, 8, 9, 10, 11, 12 ...)" in (
        _load_error(path)
    )


def test_drop_unobserved_remaps_landmarks(tmp_path: Path, arrays: dict[str, np.ndarray]) -> None:
    original = from_arrays(arrays, "linear")
    d = load(_write(tmp_path, _without_landmarks(arrays, [0, 3])), drop_unobserved=True)
    np.testing.assert_array_equal(d.landmark_ids, [1, 2, 4])
    assert d.n_landmarks == 3
    np.testing.assert_array_equal(d.gt_landmarks, original.gt_landmarks)
    np.testing.assert_array_equal(d.landmark_idx, original.landmark_idx)
    np.testing.assert_array_equal(d.measurements, original.measurements)
    assert d.n_cols == original.n_cols


# --------------------------------------------------------------------------------------
# Model resolution
# --------------------------------------------------------------------------------------


def test_model_argument_beats_file_key_and_name(tmp_path: Path, arrays) -> None:
    path = _write(tmp_path, {**arrays, "model": np.array("linear")}, "my_nonlinear.npz")
    d = load(path, model="bearing_range")
    assert (d.model, d.model_source) == ("bearing_range", "argument")


def test_file_key_beats_name(tmp_path: Path, arrays: dict[str, np.ndarray]) -> None:
    path = _write(tmp_path, {**arrays, "model": np.array("linear")}, "run_nonlinear.npz")
    d = load(path)
    assert (d.model, d.model_source) == ("linear", "file")


def test_bytes_model_key(tmp_path: Path, arrays: dict[str, np.ndarray]) -> None:
    path = _write(tmp_path, {**arrays, "model": np.array(b"linear")}, "anything.npz")
    assert load(path).model == "linear"


@pytest.mark.parametrize(
    ("stem", "model"),
    [("2d_nonlinear", "bearing_range"), ("2d_linear_loop", "linear"), ("MY_LINEAR", "linear")],
)
def test_model_from_file_name(tmp_path: Path, arrays, stem: str, model: str) -> None:
    del arrays["model"]
    d = load(_write(tmp_path, arrays, f"{stem}.npz"))
    assert (d.model, d.model_source) == (model, "filename")


def test_unknown_name_asks_for_model(tmp_path: Path, arrays: dict[str, np.ndarray]) -> None:
    del arrays["model"]
    message = _load_error(_write(tmp_path, arrays, "walk.npz"))
    assert "cannot tell the measurement model: no 'model' key" in message
    assert message.count("walk") == 1, message  # the name once, in the path
    assert "pass --model linear or --model bearing_range" in message


def test_unknown_model_argument(tmp_path: Path, arrays: dict[str, np.ndarray]) -> None:
    message = _load_error(_write(tmp_path, arrays), model="range_only")
    assert "unknown model 'range_only'" in message


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (np.array("slam"), "key 'model': unknown model 'slam'"),
        (np.array([1.0, 2.0]), "key 'model' must be a string"),
    ],
)
def test_bad_model_key(tmp_path: Path, arrays, value: np.ndarray, expected: str) -> None:
    message = _load_error(_write(tmp_path, {**arrays, "model": value}))
    assert expected in message


def test_resolve_model_order() -> None:
    assert resolve_model("linear", "bearing_range", "2d_nonlinear") == ("linear", "argument")
    assert resolve_model(None, "bearing_range", "2d_linear") == ("bearing_range", "file")
    assert resolve_model(None, None, "2d_nonlinear") == ("bearing_range", "filename")
    with pytest.raises(DatasetError, match="pass --model"):
        resolve_model(None, None, "sim_bearing_range")


def test_from_arrays_ignores_model_and_meta_keys(arrays: dict[str, np.ndarray]) -> None:
    arrays["model"] = np.array("linear")
    arrays["__header__"] = np.array(b"x")
    d = from_arrays(arrays, "bearing_range", name="again")
    assert (d.model, d.model_source, d.name, d.path) == ("bearing_range", "argument", "again", None)


def test_dataset_error_is_a_value_error() -> None:
    assert issubclass(DatasetError, ValueError)


# --------------------------------------------------------------------------------------
# StateLayout
# --------------------------------------------------------------------------------------


def test_layout_sizes() -> None:
    layout = StateLayout(4, 3)
    assert (layout.n_cols, layout.landmark_offset, layout.n_rows(5)) == (14, 8, 2 * 4 + 2 * 5)


def test_layout_split_join_round_trip() -> None:
    rng = np.random.default_rng(3)
    layout = StateLayout(5, 2)
    x = rng.normal(size=layout.n_cols)
    traj, landmarks = layout.split(x)
    assert traj.shape == (5, 2)
    assert landmarks.shape == (2, 2)
    np.testing.assert_array_equal(layout.join(traj, landmarks), x)
    np.testing.assert_array_equal(traj[3], x[layout.pose_slice(3)])
    np.testing.assert_array_equal(landmarks[1], x[layout.landmark_slice(1)])
    traj[:] = 0.0  # split returns copies
    assert np.all(x[:10] != 0.0)


def test_layout_slices_tile_the_state() -> None:
    layout = StateLayout(3, 4)
    covered = np.zeros(layout.n_cols, dtype=int)
    for i in range(layout.n_poses):
        covered[layout.pose_slice(i)] += 1
    for j in range(layout.n_landmarks):
        covered[layout.landmark_slice(j)] += 1
    np.testing.assert_array_equal(covered, 1)
    assert layout.pose_slice(2) == slice(4, 6)
    assert layout.landmark_slice(0) == slice(6, 8)


def test_layout_columns_are_vectorized_slices() -> None:
    layout = StateLayout(6, 5)
    poses = np.array([[0, 5], [2, 2]])
    landmarks = np.array([4, 0, 1])
    cols = layout.pose_columns(poses)
    assert cols.shape == poses.shape
    assert cols.dtype == np.int64
    np.testing.assert_array_equal(
        cols, [[layout.pose_slice(i).start for i in row] for row in poses]
    )
    np.testing.assert_array_equal(
        layout.landmark_columns(landmarks), [layout.landmark_slice(j).start for j in landmarks]
    )


def test_layout_rejects_bad_indices_and_shapes() -> None:
    layout = StateLayout(2, 1)
    with pytest.raises(IndexError, match="pose 2 out of range"):
        layout.pose_slice(2)
    with pytest.raises(IndexError, match="landmark -1 out of range"):
        layout.landmark_slice(-1)
    with pytest.raises(ValueError, match="layout expects 6"):
        layout.split(np.zeros(5))
    with pytest.raises(ValueError, match="expected trajectory"):
        layout.join(np.zeros((2, 2)), np.zeros((2, 2)))


# --------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------


def _result(**changes) -> Result:
    fields = {
        "run": RunId("native", "lu_colamd"),
        "model": "linear",
        "trajectory": np.arange(6.0).reshape(3, 2),
        "landmarks": np.ones((2, 2)),
        "cost": 12.5,
    }
    return Result(**{**fields, **changes})


def test_result_arrays_are_read_only_copies() -> None:
    trajectory = np.zeros((3, 2))
    result = _result(trajectory=trajectory)
    trajectory[0, 0] = 7.0
    assert result.trajectory[0, 0] == 0.0
    assert not result.trajectory.flags.writeable
    assert not result.landmarks.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        result.landmarks[0, 0] = 1.0


def test_result_shapes_are_checked() -> None:
    with pytest.raises(ValueError, match=r"trajectory must have shape \(n_poses, 2\)"):
        _result(trajectory=np.zeros(6))
    with pytest.raises(ValueError, match=r"landmarks must have shape \(n_landmarks, 2\)"):
        _result(landmarks=np.zeros((2, 3)))


def test_result_label_state_and_factor_nnz() -> None:
    factor = scipy.sparse.csr_array(np.triu(np.ones((4, 4))))
    result = _result(factor=factor)
    assert result.label == "native:lu_colamd"
    assert (result.backend, result.method) == ("native", "lu_colamd")
    assert result.factor_nnz == 10
    np.testing.assert_array_equal(result.state, np.concatenate([np.arange(6.0), np.ones(4)]))


def test_result_json_dict() -> None:
    record = IterationRecord(1, 100.0, 12.5, float("nan"), timings={"solve": 0.25})
    result = _result(trace=[record], timings={"total": 0.5}, cost=float("inf"), notes=["x"])
    out = json.loads(json.dumps(result.to_json_dict()))
    assert out["cost"] is None
    assert (out["backend"], out["method"], out["model"]) == ("native", "lu_colamd", "linear")
    assert out["run"] == {
        "backend": "native",
        "optimizer": None,
        "ordering": None,
        "solver": "lu_colamd",
        "fault": None,
        "label": "native:lu_colamd",
    }
    assert out["timings"] == {"total": 0.5}
    assert out["trajectory"] == np.arange(6.0).reshape(3, 2).tolist()
    assert out["landmarks"] == [[1.0, 1.0], [1.0, 1.0]]
    assert out["trace"] == [
        {
            "iteration": 1,
            "cost_before": 100.0,
            "cost_after": 12.5,
            "step_norm": None,
            "accepted": True,
            "damping": None,
            "timings": {"solve": 0.25},
        }
    ]
    assert out["notes"] == ["x"]
    summary = result.to_json_dict(include_estimate=False)
    assert "trajectory" not in summary
    assert "landmarks" not in summary


def test_result_from_a_dataset_is_a_dataset_shape() -> None:
    d: Dataset = tiny_dataset("linear", np.random.default_rng(4))
    result = _result(trajectory=d.gt_traj, landmarks=d.gt_landmarks)
    np.testing.assert_array_equal(result.state, d.gt_state)


@pytest.mark.parametrize(
    ("run", "method"),
    [
        (RunId("native", "qr_colamd"), "qr_colamd"),
        (RunId("native", "lu_colamd", "gn"), "gn/lu_colamd"),
        (RunId("native", "lu_colamd", "lm", fault="sigma_inverse"), "lm/lu_colamd[sigma_inverse]"),
        (RunId("gtsam", "multifrontal_qr", "direct", "metis"), "direct/metis/multifrontal_qr"),
    ],
)
def test_run_id_derives_its_labels(run: RunId, method: str) -> None:
    assert run.method == method
    assert run.label == f"{run.backend}:{method}"
    assert _result(run=run).label == run.label
