"""Estimates of a pose graph written by other solvers, and the precision their text holds.

==========  ===========================================  ==========================
format      lines                                         written by
==========  ===========================================  ==========================
``g2o``     ``VERTEX_SE2 id x y theta``,                  g2o's ``save``,
            ``VERTEX_XY id x y`` (edges, ``FIX`` skipped) ``gtsam.writeG2o``
``tum``     ``timestamp x y z qx qy qz qw``               evo, TUM tools (planar only:
                                                          ``z = qx = qy = 0``)
``poses``   ``id x y theta``                              Ceres' ``pose_graph_2d``
``npz``     arrays ``poses`` (n, 3), ``pose_ids`` (n,),   numpy (``solve --output``)
            ``landmarks`` (m, 2), ``landmark_ids`` (m,)
==========  ===========================================  ==========================

A TUM pose's timestamp is its pose id (matching by order instead is `match`'s
``by='order'``); its heading is ``2 atan2(qz, qw)``. Every problem is one
`native.schema.pose_graph.PoseGraphError` naming ``file:line`` (exit code 2 in the CLI).

Text estimates are often rounded (``gtsam.writeG2o`` and g2o's ``save`` write 6 significant
digits): `EstimateFile.significant_digits` is the most digits any value of the file carries,
and `rounding_bound` the half unit in the last place each value then has.
"""

from __future__ import annotations

import io as _io
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, get_args

import numpy as np

from ..schema.pose_graph import PoseGraph, PoseGraphError

EstimateFormat = Literal["g2o", "tum", "poses", "npz"]
"""Estimate formats (module docstring)."""

ESTIMATE_FORMATS: tuple[str, ...] = get_args(EstimateFormat)

SUFFIXES: dict[str, EstimateFormat] = {".g2o": "g2o", ".tum": "tum", ".npz": "npz"}
"""Suffixes that fix the format when reading; other text files are told apart by their lines
(`sniff_format`)."""

FULL_PRECISION_DIGITS = 15
"""A file whose values carry this many significant digits or more holds doubles as they were
(``repr`` writes 15-17): its rounding is taken as one unit in the last place of a double."""

PLANAR_TOLERANCE = 1e-6
"""Largest |z| [m] and |qx|, |qy| of a TUM pose that is still planar (a 3D trajectory has
z and roll/pitch of centimetres and hundredths at least)."""

QUATERNION_NORM_TOLERANCE = 1e-3
"""Largest | ||q|| - 1 | accepted (6-digit files are within 1e-6 of unit norm)."""

SKIPPED_G2O_TAGS = ("EDGE_", "FIX", "PARAMS_")
"""Tag prefixes of g2o lines that are not vertices: edges, fixed-vertex lists, parameters."""

PLANAR_G2O_TAGS = {"VERTEX_SE2": 3, "VERTEX_XY": 2}
"""Vertex tags of a planar estimate and their value counts."""


@dataclass(frozen=True, eq=False)
class EstimateFile:
    """An estimate as a file holds it, in the file's ids and order."""

    path: Path
    """The file."""
    format: EstimateFormat
    """Its format."""
    pose_ids: np.ndarray | None
    """Id of each pose (n,), int64; None for a TUM file whose timestamps are not integers
    (then only matching by order applies)."""
    poses: np.ndarray
    """Poses (n, 3) ``(x, y, theta)`` [m, m, rad]."""
    pose_lines: np.ndarray
    """1-based line of each pose (n,) (0 for ``npz``)."""
    landmark_ids: np.ndarray
    """Id of each landmark (m,), int64."""
    landmarks: np.ndarray
    """Landmarks (m, 2) [m]."""
    landmark_lines: np.ndarray
    """1-based line of each landmark (m,)."""
    significant_digits: int | None
    """Most significant digits of any value; None for binary files (full double)."""
    pose_rounding: np.ndarray
    """Half unit in the last place of each pose value (n, 3), as the file holds it."""
    landmark_rounding: np.ndarray
    """Likewise of each landmark value (m, 2)."""

    @property
    def full_precision(self) -> bool:
        """Whether the file holds doubles (binary, or >= `FULL_PRECISION_DIGITS` digits)."""
        digits = self.significant_digits
        return digits is None or digits >= FULL_PRECISION_DIGITS


def significant_digits(token: str) -> int:
    """Significant digits of a decimal token (``-1.23457e-05`` -> 6, ``0.0100`` -> 3; trailing
    zeros count, so ``100`` -> 3: a file's precision is the most digits of any of its values)."""
    mantissa = token.lstrip("+-").split("e")[0].split("E")[0]
    digits = mantissa.replace(".", "").lstrip("0")
    return len(digits)


def rounding_bound(values: np.ndarray, digits: int | None) -> np.ndarray:
    """Half unit in the last place of ``values`` written with ``digits`` significant digits
    (same shape): ``0.5 10^(floor(log10|v|) - digits + 1)``, 0 for an exact 0; one double
    ulp when ``digits`` is None or >= `FULL_PRECISION_DIGITS`."""
    v = np.abs(np.asarray(values, dtype=float))
    if digits is None or digits >= FULL_PRECISION_DIGITS:
        return np.spacing(v)
    with np.errstate(divide="ignore"):
        exponent = np.floor(np.log10(np.where(v > 0, v, 1.0)))
    return np.where(v > 0, 0.5 * 10.0 ** (exponent - digits + 1), 0.0)


def sniff_format(path: str | Path, text: str) -> EstimateFormat:
    """The format of a text estimate: by suffix (`SUFFIXES`), else its first data line (a
    ``VERTEX`` tag: g2o; 8 numbers: TUM; 4: ``id x y theta``)."""
    suffix = Path(path).suffix.lower()
    if suffix in SUFFIXES:
        return SUFFIXES[suffix]
    for number, line in enumerate(text.splitlines(), start=1):
        tokens = line.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        if tokens[0].startswith(("VERTEX", "EDGE", "FIX")):
            return "g2o"
        if len(tokens) == 8:
            return "tum"
        if len(tokens) == 4:
            return "poses"
        raise PoseGraphError(
            f"{path}:{number}: cannot tell the estimate format from {len(tokens)} values "
            f"(TUM has 8, 'id x y theta' 4); pass --estimate-format {'|'.join(ESTIMATE_FORMATS)}"
        )
    raise PoseGraphError(f"{path}: the estimate holds no poses")


def read_estimate(path: str | Path, fmt: EstimateFormat | str | None = None) -> EstimateFile:
    """Read an estimate file (`sniff_format` when ``fmt`` is None).

    Raises
    ------
    PoseGraphError
        One line naming ``file:line``: unreadable, a 3D or non-planar pose, a duplicate id,
        unsorted TUM timestamps, a non-finite value, a malformed line.
    """
    path = Path(path)
    if fmt is not None and fmt not in ESTIMATE_FORMATS:
        choices = ", ".join(ESTIMATE_FORMATS)
        raise PoseGraphError(f"unknown estimate format {fmt!r}; choose {choices}")
    if fmt == "npz" or (fmt is None and path.suffix.lower() == ".npz"):
        return _read_npz(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or exc
        raise PoseGraphError(f"cannot read estimate {path}: {reason}") from None
    name: EstimateFormat = fmt or sniff_format(path, text)  # type: ignore[assignment]
    from .estimate_text import parse  # it imports this module's constants

    return parse(path, text, name)


def _read_npz(path: Path) -> EstimateFile:
    """An ``npz`` estimate (module docstring); pose ids default to 0..n-1."""
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: np.asarray(data[k]) for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise PoseGraphError(f"cannot read estimate {path}: {exc}") from None
    if "poses" not in arrays:
        course = [k for k in ("x", "traj", "trajectory") if k in arrays]
        hint = f" (it holds {course[0]!r}: a course state, not a pose graph)" if course else ""
        raise PoseGraphError(f"{path}: an npz estimate needs 'poses' (n, 3){hint}")
    poses = _array(path, arrays, "poses", 3)
    landmarks = _array(path, arrays, "landmarks", 2) if "landmarks" in arrays else np.zeros((0, 2))
    pose_ids = _ids(path, arrays, "pose_ids", len(poses))
    landmark_ids = _ids(path, arrays, "landmark_ids", len(landmarks))
    return EstimateFile(
        path=path,
        format="npz",
        pose_ids=pose_ids,
        poses=poses,
        pose_lines=np.zeros(len(poses), dtype=np.int64),
        landmark_ids=landmark_ids,
        landmarks=landmarks,
        landmark_lines=np.zeros(len(landmarks), dtype=np.int64),
        significant_digits=None,
        pose_rounding=rounding_bound(poses, None),
        landmark_rounding=rounding_bound(landmarks, None),
    )


def _array(path: Path, arrays: dict[str, np.ndarray], key: str, width: int) -> np.ndarray:
    a = arrays[key]
    if a.ndim != 2 or a.shape[1] != width or not np.issubdtype(a.dtype, np.number):
        raise PoseGraphError(f"{path}: {key!r} has shape {a.shape}; expected (n, {width}) numbers")
    a = a.astype(float)
    bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
    if bad.size:
        raise PoseGraphError(f"{path}: {key}[{bad[0]}] is not finite: {a[bad[0]].tolist()}")
    return a


def _ids(path: Path, arrays: dict[str, np.ndarray], key: str, n: int) -> np.ndarray:
    if key not in arrays:
        return np.arange(n, dtype=np.int64)
    ids = arrays[key].reshape(-1)
    if ids.shape != (n,) or not np.issubdtype(ids.dtype, np.integer):
        raise PoseGraphError(f"{path}: {key!r} must be {n} integers, got {ids.dtype} {ids.shape}")
    unique, counts = np.unique(ids, return_counts=True)
    if (counts > 1).any():
        raise PoseGraphError(f"{path}: {key} repeats id {int(unique[counts > 1][0])}")
    return ids.astype(np.int64)


@dataclass(frozen=True, eq=False)
class MatchedEstimate:
    """An estimate in the problem's pose and landmark order."""

    poses: np.ndarray
    """(n_poses, 3) [m, m, rad]."""
    landmarks: np.ndarray
    """(n_landmarks, 2) [m]."""
    rounding: np.ndarray
    """Rounding bound of each tangent coordinate, `native.schema.pose_graph.PoseGraphLayout`
    order (n_cols,): the file's half unit in the last place of x, y, theta, lx, ly."""
    source: EstimateFile
    """The file it came from."""


Match = Literal["id", "order"]
"""How estimate poses are paired with the problem's: by id (TUM: timestamp), or by order."""


def match(
    graph: PoseGraph, est: EstimateFile, by: Match = "id", *, poses_only: bool = False
) -> MatchedEstimate:
    """``est`` in ``graph``'s order (``poses_only``: its landmarks are neither needed nor
    used, as for a ground-truth trajectory; the result then has none).

    Raises
    ------
    PoseGraphError
        Naming the first missing or extra id (with its line), landmarks given for a graph
        without landmarks or missing for one with them, or a count mismatch (``order``).
    """
    where = str(est.path)
    if by == "order":
        if len(est.poses) != graph.n_poses:
            raise PoseGraphError(
                f"{where}: the estimate has {len(est.poses)} poses, the problem {graph.n_poses}"
            )
        pose_rows = np.arange(graph.n_poses)
    else:
        if est.pose_ids is None:
            raise PoseGraphError(
                f"{where}: TUM timestamps are not integers, so they are not pose ids; "
                "pass --match order to pair poses by their order"
            )
        pose_rows = _rows(where, "pose", graph.pose_ids, est.pose_ids, est.pose_lines)
    if poses_only:
        return MatchedEstimate(
            poses=est.poses[pose_rows].copy(),
            landmarks=np.zeros((0, 2)),
            rounding=est.pose_rounding[pose_rows].reshape(-1),
            source=est,
        )
    if graph.n_landmarks == 0 and len(est.landmarks):
        line = int(est.landmark_lines[0])
        at = f":{line}" if line else ""
        raise PoseGraphError(
            f"{where}{at}: landmark id {int(est.landmark_ids[0])} given, but the problem has "
            "no landmarks"
        )
    if graph.n_landmarks and not len(est.landmarks):
        raise PoseGraphError(
            f"{where}: the estimate has no landmarks; the problem has {graph.n_landmarks} "
            f"(first id {int(graph.landmark_ids[0])}); {est.format} "
            + ("holds poses only: use g2o or npz" if est.format in ("tum", "poses") else "")
        )
    lm_rows = _rows(where, "landmark", graph.landmark_ids, est.landmark_ids, est.landmark_lines)
    rounding = np.concatenate(
        [est.pose_rounding[pose_rows].reshape(-1), est.landmark_rounding[lm_rows].reshape(-1)]
    )
    return MatchedEstimate(
        poses=est.poses[pose_rows].copy(),
        landmarks=est.landmarks[lm_rows].copy().reshape(-1, 2),
        rounding=rounding,
        source=est,
    )


def _rows(
    where: str, kind: str, wanted: np.ndarray, given: np.ndarray, lines: np.ndarray
) -> np.ndarray:
    """Row of ``given`` holding each id of ``wanted``; errors name the first missing/extra."""
    position = {int(i): k for k, i in enumerate(given.tolist())}
    missing = [int(i) for i in wanted.tolist() if int(i) not in position]
    if missing:
        raise PoseGraphError(
            f"{where}: {kind} id {missing[0]} of the problem is missing from the estimate "
            f"({len(missing)} missing)"
        )
    expected = set(wanted.tolist())
    extra = [k for k, i in enumerate(given.tolist()) if int(i) not in expected]
    if extra:
        k = extra[0]
        at = f":{int(lines[k])}" if int(lines[k]) else ""
        raise PoseGraphError(
            f"{where}{at}: {kind} id {int(given[k])} is not a {kind} of the problem "
            f"({len(extra)} extra)"
        )
    return np.array([position[int(i)] for i in wanted.tolist()], dtype=np.int64)


def npz_bytes(graph: PoseGraph, poses: np.ndarray, landmarks: np.ndarray) -> bytes:
    """The ``npz`` estimate of ``(poses (n, 3), landmarks (m, 2))`` in ``graph``'s ids."""
    buffer = _io.BytesIO()
    np.savez(
        buffer,
        poses=np.asarray(poses, dtype=float),
        pose_ids=graph.pose_ids,
        landmarks=np.asarray(landmarks, dtype=float).reshape(-1, 2),
        landmark_ids=graph.landmark_ids,
    )
    return buffer.getvalue()
