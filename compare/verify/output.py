"""``solve --output FILE`` (the estimate, in the field's formats) and ``--ground-truth``.

Pose graphs: the format comes from ``--output-format`` or the suffix (`OUTPUT_SUFFIXES`):
g2o with the problem's edges, TUM with the pose id as timestamp, ``id x y theta``, npz
(`native.io.estimates`); every float by ``repr``. Course datasets: ``.npz`` (``x``, ``traj``,
``landmarks``), ``.npy`` or ``.csv`` (`native.io.course_state`). The path is checked before
any work (not a folder, its folder writable) and written atomically; with several methods the
first result is written.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from compare.errors import UsageError
from native.io.estimates import ESTIMATE_FORMATS, EstimateFormat
from native.schema.dataset import Dataset, Result
from native.schema.pose_graph import PoseGraph, PoseGraphEstimate

if TYPE_CHECKING:
    from native.pose_graph.trajectory_metrics import TrajectoryErrors

OUTPUT_SUFFIXES: dict[str, EstimateFormat] = {
    ".g2o": "g2o",
    ".tum": "tum",
    ".txt": "poses",
    ".npz": "npz",
}
"""Pose-graph estimate format of each ``--output`` suffix (``.txt``: Ceres' ``id x y theta``)."""


def check_output_path(path: Path | None, option: str = "--output") -> None:
    """Refuse, before any work, an output file (``option``) that is a folder or cannot be
    written."""
    if path is None:
        return
    path = Path(path)
    if path.is_dir():
        raise UsageError(f"{option} {path}: it is a folder; give a file name")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"{option} {path}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise UsageError(f"{option} {path}: not writable")


def pose_graph_format(path: Path, fmt: str | None, graph: PoseGraph) -> EstimateFormat:
    """The output format, checked against what ``graph`` needs (before any work)."""
    name = fmt or OUTPUT_SUFFIXES.get(path.suffix.lower())
    if name is None:
        raise UsageError(
            f"--output {path}: cannot tell the format from {path.suffix or 'no suffix'!r}; use "
            f"{', '.join(OUTPUT_SUFFIXES)} or --output-format {'|'.join(ESTIMATE_FORMATS)}"
        )
    if name in ("tum", "poses") and graph.n_landmarks:
        raise UsageError(
            f"--output {path}: {name} holds poses only and {graph.name} has "
            f"{graph.n_landmarks} landmarks; write .g2o or .npz"
        )
    if name == "g2o" and graph.bearing_range.size:
        raise UsageError(f"--output {path}: g2o has no bearing-range edge; write .npz")
    shared = np.intersect1d(graph.pose_ids, graph.landmark_ids)
    if name == "g2o" and shared.size:
        raise UsageError(
            f"--output {path}: g2o gives poses and landmarks one id space, and {graph.name} "
            f"uses id {int(shared[0])} for both; write .npz"
        )
    return name  # type: ignore[return-value]


def write_pose_graph_estimate(
    path: Path, fmt: EstimateFormat, graph: PoseGraph, poses: np.ndarray, landmarks: np.ndarray
) -> Path:
    """Write the estimate atomically (`native.io.estimates`)."""
    from native.io.estimate_text import text_lines
    from native.io.estimates import npz_bytes
    from native.io.write import atomic_write

    data: str | bytes
    if fmt == "npz":
        data = npz_bytes(graph, poses, landmarks)
    else:
        data = "\n".join(text_lines(graph, poses, landmarks, fmt)) + "\n"
    try:
        return atomic_write(path, data)
    except OSError as exc:
        raise UsageError(f"--output {path}: cannot write ({exc.strerror or exc})") from None


def check_course_output(path: Path, fmt: str | None) -> None:
    """A course ``--output`` must be .npz, .npy or .csv; ``--output-format`` does not apply."""
    from native.io.course_state import STATE_SUFFIXES

    if fmt is not None:
        raise UsageError("--output-format applies to pose graphs; a course state is .npz/.npy/.csv")
    if path.suffix.lower() not in STATE_SUFFIXES:
        raise UsageError(f"--output {path}: a course estimate is {', '.join(STATE_SUFFIXES)}")


def write_course_estimate(path: Path, dataset: Dataset, x: np.ndarray) -> Path:
    """Write the course state atomically (`native.io.course_state`)."""
    from native.io.course_state import write_state

    try:
        return write_state(path, dataset.layout, x)
    except OSError as exc:
        raise UsageError(f"--output {path}: cannot write ({exc.strerror or exc})") from None


def ground_truth_lines(
    runs: list[tuple[str, np.ndarray]],
    truth: np.ndarray,
    delta: int,
    errors: Sequence[TrajectoryErrors] | None = None,
) -> str:
    """One ATE/RPE table (`compare.verify.report.trajectory_table`) per ``(label, poses (n,
    3))``, against ``truth`` (n, 3); ``errors``: each run's, when already computed."""
    from .ground_truth import errors_against
    from .report import trajectory_table

    out = []
    for k, (label, poses) in enumerate(runs):
        out.append(f"{label}: trajectory error against ground truth")
        run_errors = errors_against(poses, truth, delta) if errors is None else errors[k]
        out.append(trajectory_table(run_errors))
    return "\n".join(out)


def course_outputs(args: argparse.Namespace, dataset: Dataset, results: Sequence[Result]) -> None:
    """``--ground-truth`` tables and the ``--output`` file of a course ``solve``."""
    from .ground_truth import course_truth

    if args.ground_truth is not None:
        truth = course_truth(dataset, args.ground_truth)
        runs = [
            (r.label, np.column_stack([r.trajectory, np.zeros(len(r.trajectory))])) for r in results
        ]
        print(ground_truth_lines(runs, truth, args.delta))
    if args.output is not None and results:
        first = results[0]
        x = dataset.layout.join(first.trajectory, first.landmarks)
        print(f"wrote {write_course_estimate(args.output, dataset, x)} ({first.label})")


def pose_graph_outputs(
    args: argparse.Namespace,
    graph: PoseGraph,
    results: Sequence[PoseGraphEstimate],
    fmt: EstimateFormat | None,
) -> list[TrajectoryErrors] | None:
    """``--ground-truth`` tables and the ``--output`` file of a pose-graph ``solve``; each
    run's ATE/RPE (for the JSON document), None without ``--ground-truth``."""
    from .ground_truth import errors_against, pose_graph_truth

    errors = None
    if args.ground_truth is not None:
        truth = pose_graph_truth(graph, args.ground_truth, args.format)
        errors = [errors_against(r.poses, truth, args.delta) for r in results]
        runs = [(r.label, r.poses) for r in results]
        print(ground_truth_lines(runs, truth, args.delta, errors))
    if args.output is not None and fmt is not None and results:
        first = results[0]
        path = write_pose_graph_estimate(args.output, fmt, graph, first.poses, first.landmarks)
        print(f"wrote {path} ({first.label}, {fmt})")
    return errors
