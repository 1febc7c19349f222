"""Text estimates (g2o vertices, TUM, ``id x y theta``): parsing with the digits each value
carries, and writing with ``repr`` precision. Formats: `native.io.estimates`."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..schema.pose_graph import PoseGraph, PoseGraphError
from .estimates import (
    PLANAR_G2O_TAGS,
    PLANAR_TOLERANCE,
    QUATERNION_NORM_TOLERANCE,
    SKIPPED_G2O_TAGS,
    EstimateFile,
    EstimateFormat,
    rounding_bound,
    significant_digits,
)

ID_TOLERANCE = 1e-9
"""Largest distance of a TUM timestamp from an integer for it to be a pose id."""


class _Rows:
    """Vertices collected line by line: ids, value tokens, lines; converted to numbers (and
    their digits counted) once, for all of them, by `arrays`."""

    def __init__(self, path: Path, kind: str, width: int) -> None:
        self.path, self.kind, self.width = path, kind, width
        self.ids: list[int] = []
        self.tokens: list[list[str]] = []
        self.counted: list[list[str]] = []
        self.lines: list[int] = []
        self.seen: dict[int, int] = {}
        self.digits = 0

    def add(
        self, line: int, ident: int, tokens: list[str], digits_of: list[str] | None = None
    ) -> None:
        """Add one vertex; its digits are counted over ``digits_of`` (default ``tokens``)."""
        if ident in self.seen:
            raise PoseGraphError(
                f"{self.path}:{line}: {self.kind} id {ident} repeats line {self.seen[ident]}"
            )
        self.seen[ident] = line
        self.ids.append(ident)
        self.tokens.append(tokens)
        self.lines.append(line)
        if digits_of is not None:
            self.counted.append(digits_of)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(ids (n,), values (n, width), lines (n,))``, and `digits` set; the first value
        that is not a number, or not finite, is an error naming its line."""
        try:
            values = np.array(self.tokens, dtype=float).reshape(-1, self.width)
        except ValueError:
            for line, tokens in zip(self.lines, self.tokens, strict=True):
                _numbers(self.path, line, tokens)  # raises on the first bad token
            raise
        bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
        if bad.size:
            k = int(bad[0])
            raise PoseGraphError(
                f"{self.path}:{self.lines[k]}: {self.kind} {self.ids[k]} is not finite: "
                f"{' '.join(self.tokens[k])}"
            )
        counted = self.counted or self.tokens
        self.digits = max((significant_digits(t) for row in counted for t in row), default=0)
        return np.array(self.ids, dtype=np.int64), values, np.array(self.lines, dtype=np.int64)


def _numbers(path: Path, line: int, tokens: list[str]) -> list[float]:
    try:
        return [float(t) for t in tokens]
    except ValueError:
        bad = next(t for t in tokens if not _is_number(t))
        raise PoseGraphError(f"{path}:{line}: {bad!r} is not a number") from None


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _integer(path: Path, line: int, token: str, what: str) -> int:
    try:
        return int(token)
    except ValueError:
        raise PoseGraphError(f"{path}:{line}: {what} {token!r} is not an integer") from None


def _data_lines(text: str, skipped: tuple[str, ...] = ()) -> list[tuple[int, list[str]]]:
    """``(line number, tokens)`` of the lines that are neither blank, comments, nor start with
    a ``skipped`` prefix (those are not split: a g2o estimate written with its problem's
    edges is mostly edges)."""
    out = []
    for number, line in enumerate(text.splitlines(), start=1):
        if skipped and line.lstrip().startswith(skipped):
            continue
        tokens = line.split()
        if tokens and not tokens[0].startswith("#"):
            out.append((number, tokens))
    return out


def parse(path: Path, text: str, fmt: EstimateFormat) -> EstimateFile:
    """The `EstimateFile` of a text estimate in ``fmt`` (not ``npz``)."""
    poses = _Rows(path, "pose", 3)
    landmarks = _Rows(path, "landmark", 2)
    quaternion_rounding: list[float] = []
    stamps: list[float] = []
    for line, tokens in _data_lines(text, SKIPPED_G2O_TAGS if fmt == "g2o" else ()):
        if fmt == "g2o":
            _g2o_line(path, line, tokens, poses, landmarks)
        elif fmt == "poses":
            if len(tokens) != 4:
                raise PoseGraphError(
                    f"{path}:{line}: 'id x y theta' needs 4 values, found {len(tokens)}"
                )
            poses.add(line, _integer(path, line, tokens[0], "pose id"), tokens[1:])
        elif fmt == "tum":
            quaternion_rounding.append(_tum_line(path, line, tokens, poses, stamps))
        else:
            raise PoseGraphError(f"{path}: {fmt} is not a text estimate format")
    if not poses.ids:
        raise PoseGraphError(f"{path}: the estimate holds no poses")
    ids, values, lines = poses.arrays()
    lm_ids, lm_values, lm_lines = landmarks.arrays()
    digits = max(poses.digits, landmarks.digits)
    pose_rounding = rounding_bound(values, digits)
    pose_ids: np.ndarray | None = ids
    if fmt == "tum":
        pose_rounding[:, 2] = np.maximum(pose_rounding[:, 2], quaternion_rounding)
        t = np.array(stamps)
        integral = bool(np.all(np.abs(t - np.rint(t)) <= ID_TOLERANCE))
        pose_ids = np.rint(t).astype(np.int64) if integral else None
    return EstimateFile(
        path=path,
        format=fmt,
        pose_ids=pose_ids,
        poses=values,
        pose_lines=lines,
        landmark_ids=lm_ids,
        landmarks=lm_values,
        landmark_lines=lm_lines,
        significant_digits=digits,
        pose_rounding=pose_rounding,
        landmark_rounding=rounding_bound(lm_values, digits),
    )


def _g2o_line(path: Path, line: int, tokens: list[str], poses: _Rows, landmarks: _Rows) -> None:
    tag = tokens[0]
    if tag.startswith(SKIPPED_G2O_TAGS):
        return
    width = PLANAR_G2O_TAGS.get(tag)
    if width is None:
        kind = "a 3D vertex" if "SE3" in tag or "XYZ" in tag else "not a planar vertex"
        raise PoseGraphError(
            f"{path}:{line}: {tag} is {kind}; an estimate has VERTEX_SE2 and VERTEX_XY lines"
        )
    if len(tokens) != 2 + width:
        raise PoseGraphError(f"{path}:{line}: {tag} needs an id and {width} values")
    rows = poses if tag == "VERTEX_SE2" else landmarks
    rows.add(line, _integer(path, line, tokens[1], "vertex id"), tokens[2:])


def _tum_line(path: Path, line: int, tokens: list[str], poses: _Rows, stamps: list[float]) -> float:
    """Add one TUM pose; returns the rounding bound of its heading [rad]."""
    if len(tokens) != 8:
        raise PoseGraphError(f"{path}:{line}: a TUM line has 8 values, found {len(tokens)}")
    t, _, _, z, qx, qy, qz, qw = _numbers(path, line, tokens)
    if stamps and not t > stamps[-1]:
        what = "repeats" if t == stamps[-1] else "comes before"
        raise PoseGraphError(
            f"{path}:{line}: timestamp {tokens[0]} {what} the previous one ({stamps[-1]!r}); "
            "TUM timestamps must increase"
        )
    if max(abs(z), abs(qx), abs(qy)) > PLANAR_TOLERANCE:
        raise PoseGraphError(
            f"{path}:{line}: pose at {tokens[0]} is not planar (z {z:g}, qx {qx:g}, qy {qy:g}); "
            "verify takes 2D poses"
        )
    norm = math.hypot(qz, qw)
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise PoseGraphError(f"{path}:{line}: quaternion norm {norm:.6g} is not 1")
    stamps.append(t)
    theta = 2.0 * math.atan2(qz, qw)
    theta = math.remainder(theta, 2.0 * math.pi)
    poses.add(line, len(stamps) - 1, [tokens[1], tokens[2], repr(theta)], tokens[1:])
    digits = max(significant_digits(tokens[6]), significant_digits(tokens[7]))
    bq = rounding_bound(np.array([qz, qw]), digits)
    return float(2.0 * (abs(qw) * bq[0] + abs(qz) * bq[1]) / max(norm * norm, 1e-300))


def tum_lines(poses: np.ndarray, timestamps: np.ndarray | None = None) -> list[str]:
    """TUM lines of planar ``poses`` (n, 3) by ``repr``: ``t x y 0 0 0 sin(theta/2)
    cos(theta/2)``; timestamps (n,) default to the pose index [s]."""
    poses = np.asarray(poses, dtype=float)
    stamps = np.arange(len(poses), dtype=float) if timestamps is None else np.asarray(timestamps)
    half = 0.5 * poses[:, 2]
    return [
        f"{t!r} {x!r} {y!r} 0.0 0.0 0.0 {qz!r} {qw!r}"
        for t, x, y, qz, qw in zip(
            np.asarray(stamps, dtype=float).tolist(),
            poses[:, 0].tolist(),
            poses[:, 1].tolist(),
            np.sin(half).tolist(),
            np.cos(half).tolist(),
            strict=True,
        )
    ]


def text_lines(
    graph: PoseGraph, poses: np.ndarray, landmarks: np.ndarray, fmt: EstimateFormat
) -> list[str]:
    """Lines of the estimate ``(poses (n, 3), landmarks (m, 2))`` of ``graph`` in ``fmt``:
    g2o with the problem's edges, TUM with the pose id as timestamp, ``id x y theta``.

    Raises
    ------
    ValueError
        What ``fmt`` cannot hold: landmarks in TUM or ``id x y theta``, bearing-range factors
        in g2o.
    """
    from . import to_text

    if fmt in ("tum", "poses") and graph.n_landmarks:
        raise ValueError(
            f"{fmt} holds poses only and this problem has {graph.n_landmarks} landmarks; "
            "write .g2o or .npz"
        )
    if fmt == "g2o":
        full = replace(graph, poses=poses, landmarks=np.asarray(landmarks).reshape(-1, 2))
        return to_text(full, "g2o").splitlines()
    if fmt == "tum":
        return tum_lines(poses, graph.pose_ids.astype(float))
    if fmt == "poses":
        return [
            " ".join([str(int(i)), *(repr(float(v)) for v in p)])
            for i, p in zip(graph.pose_ids, poses, strict=True)
        ]
    raise ValueError(f"{fmt} is not a text estimate format")
