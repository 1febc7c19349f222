"""Dataset schema shared by both pipelines: the `Dataset` type, loading and validation.

With `native.schema.layout` (the state layout) and `native.schema.results` (run identity, results,
marginal blocks) it is the schema that `slam_gtsam` may import from `native`: no solver
math, just the contract both sides agree on. Those modules' names are re-exported here.

The ``.npz`` schema (CMU 16-833 course files, and files written by `native.simulate`)::

    gt_traj        (n_poses, 2)      ground-truth robot positions [m]
    gt_landmarks   (n_landmarks, 2)  ground-truth landmark positions [m]
    odom           (n_poses-1, 2)    r[t+1] - r[t] + noise, global frame [m]
    observations   (n_obs, 4)        rows [pose_idx, landmark_idx, m1, m2]; indices as floats
    sigma_odom     (2, 2)            odometry covariance [m^2]
    sigma_landmark (2, 2)            landmark-measurement covariance
    model          ()  optional      'linear' or 'bearing_range' (written by the simulator)

Linear model: ``(m1, m2) = l - r`` [m]. Bearing-range model: ``(m1, m2) = (bearing [rad],
range [m])``, bearing ``atan2(ly - ry, lx - rx)`` of a robot that always faces +x; measured
bearings need not be wrapped. MATLAB meta keys (``__header__``, ``__version__``,
``__globals__``) and other unknown keys are ignored.

The state vector::

    x = [r0x, r0y, r1x, r1y, ..., l0x, l0y, l1x, l1y, ...]     (n_cols = 2 (n_poses + n_landmarks))

The cost convention, written once for the whole project::

    cost = sum_i || whitened_residual_i ||^2 = sum_i || Sigma_i^{-1/2} (z_i - h_i(x)) ||^2

GTSAM's ``graph.error(values)`` is half of it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .layout import StateLayout as StateLayout
from .npz_reader import DEFAULT_LIMITS, NpzError, ReadLimits, read_npz
from .results import FACTOR_KINDS as FACTOR_KINDS
from .results import MODELS as MODELS
from .results import Backend as Backend
from .results import FactorKind as FactorKind
from .results import IterationRecord as IterationRecord
from .results import MarginalBlocks as MarginalBlocks
from .results import Model as Model
from .results import Result as Result
from .results import RunId as RunId

ModelSource = Literal["argument", "file", "filename"]
"""Where a dataset's model came from: the caller, the file's ``model`` key, or its name."""

REQUIRED_KEYS: tuple[str, ...] = (
    "gt_traj",
    "gt_landmarks",
    "odom",
    "observations",
    "sigma_odom",
    "sigma_landmark",
)

INDEX_TOLERANCE = 1e-9
"""Largest distance from an integer that a float-stored index may have (they are exact in
the course files; anything further is a corrupt table, not rounding)."""


MAX_BEARING_MAGNITUDE = 1e9
"""Largest accepted |measured bearing| [rad]. Measured bearings need not be wrapped, but a
double holds an angle of magnitude b only to ~b·1.1e-16 rad: at 1e9 rad that is 1.2e-7 rad
(the wrapped residual then carries that much rounding), beyond it the angle is noise."""


class DatasetError(ValueError):
    """A dataset that cannot be used; the message is one line naming the key and the problem."""


# --------------------------------------------------------------------------------------
# Dataset
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Dataset:
    """A validated 2D SLAM dataset. Arrays are read-only copies; nothing here is mutated.

    Build one with `load` (from a file) or `from_arrays` (from memory); both validate.
    """

    name: str
    """Short name for reports, the file stem by default (``2d_linear``)."""
    model: Model
    """Measurement model of the landmark observations."""
    gt_traj: np.ndarray
    """Ground-truth robot positions, shape (n_poses, 2) [m]."""
    gt_landmarks: np.ndarray
    """Ground-truth landmark positions, shape (n_landmarks, 2) [m]."""
    odom: np.ndarray
    """Odometry ``r[t+1] - r[t]`` + noise in the global frame, shape (n_poses - 1, 2) [m]."""
    pose_idx: np.ndarray
    """Pose index of each observation, int64, shape (n_obs,)."""
    landmark_idx: np.ndarray
    """Landmark index of each observation (after any dropping), int64, shape (n_obs,)."""
    measurements: np.ndarray
    """``(m1, m2)`` of each observation, shape (n_obs, 2): ``l - r`` [m] for the linear
    model, ``(bearing [rad], range [m])`` for bearing-range."""
    sigma_odom: np.ndarray
    """Odometry covariance, symmetric positive definite, shape (2, 2)."""
    sigma_landmark: np.ndarray
    """Landmark-measurement covariance, SPD, shape (2, 2); for bearing-range in the order
    (bearing, range)."""
    landmark_ids: np.ndarray
    """Landmark index in the source file of each landmark here, int64, shape (n_landmarks,);
    ``arange(n_landmarks)`` unless unobserved landmarks were dropped."""
    path: Path | None = None
    """File the dataset came from, if any."""
    model_source: ModelSource = "argument"
    """How `model` was decided (see `resolve_model`)."""
    dropped_landmarks: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """Indices in the source file of the landmarks dropped because no observation sees them
    (``drop_unobserved``), int64, sorted; empty when none were."""

    @property
    def n_poses(self) -> int:
        """Number of robot positions."""
        return int(self.gt_traj.shape[0])

    @property
    def n_landmarks(self) -> int:
        """Number of landmarks."""
        return int(self.gt_landmarks.shape[0])

    @property
    def n_observations(self) -> int:
        """Number of landmark observations."""
        return int(self.measurements.shape[0])

    @property
    def n_odometry(self) -> int:
        """Number of odometry measurements, ``n_poses - 1``."""
        return int(self.odom.shape[0])

    @property
    def layout(self) -> StateLayout:
        """Column layout of this dataset's state."""
        return StateLayout(self.n_poses, self.n_landmarks)

    @property
    def n_rows(self) -> int:
        """Rows of the whitened system, ``M = 2 (n_odom + 1) + 2 n_obs``."""
        return self.layout.n_rows(self.n_observations)

    @property
    def n_cols(self) -> int:
        """Columns of the whitened system, ``N = 2 (n_poses + n_landmarks)``."""
        return self.layout.n_cols

    @property
    def observations(self) -> np.ndarray:
        """The observation table in the file's form, shape (n_obs, 4), indices as floats."""
        return np.column_stack([self.pose_idx, self.landmark_idx, self.measurements])

    @property
    def gt_state(self) -> np.ndarray:
        """Ground truth as a state vector, shape (n_cols,)."""
        return self.layout.join(self.gt_traj, self.gt_landmarks)

    def summary(self) -> str:
        """One line: name, model, sizes (and `dropping_note` when landmarks were dropped)."""
        text = (
            f"{self.name}: {self.model}, {self.n_poses} poses, {self.n_landmarks} landmarks, "
            f"{self.n_observations} observations (A is {self.n_rows} x {self.n_cols})"
        )
        note = self.dropping_note()
        return f"{text}; {note}" if note else text

    def dropping_note(self) -> str:
        """One line naming the dropped landmarks and the renumbering ("" when none were)."""
        dropped = self.dropped_landmarks
        if dropped.size == 0:
            return ""
        moved = np.flatnonzero(self.landmark_ids != np.arange(self.n_landmarks))
        if moved.size == 0:
            kept = "the others keep their indices"
        else:
            pairs = ", ".join(f"{int(self.landmark_ids[k])}->{int(k)}" for k in moved[:5])
            kept = (
                f"the others are renumbered, file->result {pairs}{' ...' if moved.size > 5 else ''}"
            )
        return (
            f"dropped {dropped.size} unobserved landmark(s) (file indices {_ids_text(dropped)}); "
            f"{kept} (landmark_ids in the JSON)"
        )

    def landmark_mapping(self) -> dict[str, list[int]]:
        """JSON form of the renumbering: ``landmark_ids[k]`` is the file index of landmark
        ``k`` of this dataset and its results; ``dropped_landmarks`` the file indices dropped."""
        return {
            "landmark_ids": [int(j) for j in self.landmark_ids],
            "dropped_landmarks": [int(j) for j in self.dropped_landmarks],
        }

    def to_npz_dict(self) -> dict[str, np.ndarray]:
        """Arrays in the course schema plus ``model``, ready for ``np.savez``."""
        return {
            "gt_traj": self.gt_traj,
            "gt_landmarks": self.gt_landmarks,
            "odom": self.odom,
            "observations": self.observations,
            "sigma_odom": self.sigma_odom,
            "sigma_landmark": self.sigma_landmark,
            "model": np.array(self.model),
        }


def save(dataset: Dataset, path: str | Path) -> Path:
    """Write ``dataset`` in the course schema (plus ``model``) to an uncompressed ``.npz``."""
    path = Path(path)
    arrays: dict[str, Any] = dict(dataset.to_npz_dict())
    np.savez(path, **arrays)
    return path


def resolve_model(
    requested: str | None, file_model: str | None, name: str
) -> tuple[Model, ModelSource]:
    """Decide the measurement model, most explicit first.

    1. ``requested`` (``--model``) when given;
    2. the file's own ``model`` key (written by `native.simulate`);
    3. the file name: a stem containing ``nonlinear`` is bearing-range, one containing
       ``linear`` otherwise is linear (the course names ``2d_linear*``, ``2d_nonlinear``).

    Anything else is an error asking for ``--model``: guessing would silently solve the
    wrong problem.
    """
    if requested is not None:
        if requested not in MODELS:
            raise DatasetError(f"unknown model {requested!r}; choose one of {', '.join(MODELS)}")
        return requested, "argument"  # type: ignore[return-value]
    if file_model is not None:
        if file_model not in MODELS:
            raise DatasetError(
                f"key 'model': unknown model {file_model!r}; expected one of {', '.join(MODELS)}"
            )
        return file_model, "file"  # type: ignore[return-value]
    stem = name.lower()
    if "nonlinear" in stem:
        return "bearing_range", "filename"
    if "linear" in stem:
        return "linear", "filename"
    raise DatasetError(
        "cannot tell the measurement model: no 'model' key, and the file name says neither "
        "'linear' nor 'nonlinear'; pass --model linear or --model bearing_range"
    )


def load(
    path: str | Path,
    model: str | None = None,
    *,
    drop_unobserved: bool = False,
    limits: ReadLimits = DEFAULT_LIMITS,
) -> Dataset:
    """Load and validate a dataset file.

    Parameters
    ----------
    path : str or Path
        An ``.npz`` in the course schema (see the module docstring).
    model : {'linear', 'bearing_range'}, optional
        Measurement model; when omitted, decided by `resolve_model`.
    drop_unobserved : bool
        Remove landmarks that no observation sees (they make ``AᵀA`` singular) instead of
        raising; `Dataset.landmark_ids` keeps their original indices.
    limits : ReadLimits
        Sizes the file may declare (`native.schema.npz_reader`): checked before anything is
        decompressed; keys outside the schema are never decompressed.

    Returns
    -------
    Dataset

    Raises
    ------
    DatasetError
        One line naming the file, the key and the problem.
    """
    path = Path(path)
    try:
        arrays = read_npz(path, (*REQUIRED_KEYS, "model"), limits)
    except NpzError as exc:
        raise DatasetError(str(exc)) from None
    file_model = arrays.pop("model", None)
    model_text = _model_key(file_model, path) if file_model is not None else None
    try:
        resolved, source = resolve_model(model, model_text, path.stem)
        return _build(arrays, path.stem, resolved, source, path, drop_unobserved)
    except DatasetError as exc:
        raise DatasetError(f"{path}: {exc}") from None


def from_arrays(
    arrays: Mapping[str, Any],
    model: str,
    *,
    name: str = "dataset",
    drop_unobserved: bool = False,
) -> Dataset:
    """Validate in-memory arrays in the course schema and build a `Dataset`.

    ``arrays`` holds the keys listed in the module docstring (``model`` is ignored here:
    the argument decides). Same checks and errors as `load`.
    """
    resolved, source = resolve_model(model, None, name)
    data = {k: v for k, v in arrays.items() if not k.startswith("__") and k != "model"}
    return _build(data, name, resolved, source, None, drop_unobserved)


def unobserved_landmarks(n_landmarks: int, landmark_idx: np.ndarray) -> np.ndarray:
    """Indices in ``range(n_landmarks)`` that no observation mentions, sorted, int64."""
    seen = np.zeros(n_landmarks, dtype=bool)
    seen[np.asarray(landmark_idx, dtype=np.int64)] = True
    return np.flatnonzero(~seen)


# --------------------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------------------


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _model_key(value: np.ndarray, path: Path) -> str:
    if value.shape != () or value.dtype.kind not in "US":
        raise DatasetError(f"{path}: key 'model' must be a string, got {value.dtype} {value.shape}")
    return str(value.item().decode() if value.dtype.kind == "S" else value.item())


def _numeric(arrays: Mapping[str, Any], key: str, shape: tuple[int | None, ...]) -> np.ndarray:
    if key not in arrays:
        raise DatasetError(f"missing key {key!r}")
    value = np.asarray(arrays[key])
    if value.dtype == object:
        raise DatasetError(f"key {key!r} holds Python objects; only numeric arrays are accepted")
    if value.dtype.kind not in "fiub":
        raise DatasetError(f"key {key!r} must be numeric, got dtype {value.dtype}")
    expected = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
    fits = value.ndim == len(shape) and all(
        s is None or s == v for s, v in zip(shape, value.shape, strict=True)
    )
    if not fits:
        raise DatasetError(f"key {key!r} has shape {value.shape}, expected {expected}")
    value = value.astype(float)
    if not np.all(np.isfinite(value)):
        bad = np.argwhere(~np.isfinite(value))[0]
        where = tuple(int(b) for b in bad)
        raise DatasetError(f"key {key!r} has a non-finite value at index {where}")
    return value


def _index_column(values: np.ndarray, name: str, upper: int, what: str) -> np.ndarray:
    rounded = np.rint(values)
    off = np.abs(values - rounded) > INDEX_TOLERANCE
    if off.any():
        row = int(np.flatnonzero(off)[0])
        raise DatasetError(
            f"key 'observations': {name} in row {row} is {float(values[row])!r}, not an integer"
        )
    bad = (rounded < 0) | (rounded >= upper)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise DatasetError(
            f"key 'observations': {name} {_index_text(rounded[row])} in row {row} is out of range "
            f"[0, {upper}) ({upper} {what})"
        )
    return rounded.astype(np.int64)


def _ids_text(ids: np.ndarray, shown: int = 10) -> str:
    """``3, 7, 9 ...``: the first ``shown`` indices."""
    text = ", ".join(str(int(j)) for j in ids[:shown])
    return text + (" ..." if ids.size > shown else "")


def _index_text(value: float) -> str:
    """An index for a message: its digits, or ``1e+300`` rather than 301 of them."""
    return str(int(value)) if abs(value) < 1e15 else f"{value:.3g}"


def _covariance(arrays: Mapping[str, Any], key: str) -> np.ndarray:
    sigma = _numeric(arrays, key, (2, 2))
    if not np.allclose(sigma, sigma.T, rtol=1e-12, atol=0.0):
        raise DatasetError(f"key {key!r} is not symmetric: {sigma.tolist()}")
    sigma = 0.5 * (sigma + sigma.T)
    eig = np.linalg.eigvalsh(sigma)
    if eig[0] <= 0.0 or eig[0] <= 1e-14 * eig[-1]:
        raise DatasetError(
            f"key {key!r} is not positive definite (eigenvalues {eig[0]:.3g}, {eig[1]:.3g})"
        )
    return sigma


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


def _build(
    arrays: Mapping[str, Any],
    name: str,
    model: Model,
    source: ModelSource,
    path: Path | None,
    drop_unobserved: bool,
) -> Dataset:
    gt_traj = _numeric(arrays, "gt_traj", (None, 2))
    gt_landmarks = _numeric(arrays, "gt_landmarks", (None, 2))
    odom = _numeric(arrays, "odom", (None, 2))
    observations = _numeric(arrays, "observations", (None, 4))
    sigma_odom = _covariance(arrays, "sigma_odom")
    sigma_landmark = _covariance(arrays, "sigma_landmark")
    n_poses, n_landmarks = gt_traj.shape[0], gt_landmarks.shape[0]
    if n_poses < 1:
        raise DatasetError("key 'gt_traj' is empty: at least one pose is needed")
    if odom.shape[0] != n_poses - 1:
        raise DatasetError(
            f"key 'odom' has {odom.shape[0]} rows, expected n_poses - 1 = {n_poses - 1}"
        )
    if observations.shape[0] == 0:
        raise DatasetError("key 'observations' is empty: no landmark measurements")
    if n_landmarks == 0:
        raise DatasetError("key 'gt_landmarks' is empty but observations refer to landmarks")
    pose_idx = _index_column(observations[:, 0], "pose index", n_poses, "poses")
    landmark_idx = _index_column(observations[:, 1], "landmark index", n_landmarks, "landmarks")
    measurements = observations[:, 2:4]
    if model == "bearing_range":
        short = measurements[:, 1] <= 0.0
        if short.any():
            row = int(np.flatnonzero(short)[0])
            raise DatasetError(
                f"key 'observations': range {float(measurements[row, 1])!r} in row {row} is not "
                "positive (bearing-range model)"
            )
        huge = np.abs(measurements[:, 0]) > MAX_BEARING_MAGNITUDE
        if huge.any():
            row = int(np.flatnonzero(huge)[0])
            value = float(measurements[row, 0])
            raise DatasetError(
                f"key 'observations': bearing {value:.3g} rad in row {row} is beyond "
                f"±{MAX_BEARING_MAGNITUDE:.0e} rad: a double resolves an angle that large only "
                f"to {np.spacing(abs(value)):.1g} rad; store it wrapped"
            )
    landmark_ids = np.arange(n_landmarks, dtype=np.int64)
    missing = unobserved_landmarks(n_landmarks, landmark_idx)
    if missing.size:
        if not drop_unobserved:
            raise DatasetError(
                f"{missing.size} landmark(s) never observed (indices {_ids_text(missing)}): the "
                "system is rank-deficient; drop them explicitly (--drop-unobserved)"
            )
        keep = np.setdiff1d(landmark_ids, missing)
        remap = np.full(n_landmarks, -1, dtype=np.int64)
        remap[keep] = np.arange(keep.size)
        landmark_idx = remap[landmark_idx]
        gt_landmarks = gt_landmarks[keep]
        landmark_ids = keep
    return Dataset(
        name=name,
        model=model,
        gt_traj=_readonly(gt_traj),
        gt_landmarks=_readonly(gt_landmarks),
        odom=_readonly(odom),
        pose_idx=_readonly(pose_idx),
        landmark_idx=_readonly(landmark_idx),
        measurements=_readonly(measurements),
        sigma_odom=_readonly(sigma_odom),
        sigma_landmark=_readonly(sigma_landmark),
        landmark_ids=_readonly(landmark_ids),
        path=path,
        model_source=source,
        dropped_landmarks=_readonly(missing if drop_unobserved else missing[:0]),
    )
