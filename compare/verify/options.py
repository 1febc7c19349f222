"""The options of ``verify`` (`VerifyOptions`) and reading its PROBLEM."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from native.io.estimates import Match
from native.pose_graph.factors import Convention
from native.schema.dataset import Dataset, Model
from native.schema.pose_graph import PoseGraph

from .differences import Align

if TYPE_CHECKING:  # a pose-graph verify loads none of the course models
    from native.course.linear_system import PriorWeight

Initial = Literal["file", "chordal"]
"""Start of the optimum: the problem's vertices (else chained odometry), or chordal."""

POSE_GRAPH_SUFFIXES = (".g2o", ".graph", ".txt")
"""Problem suffixes read as pose graphs (``solve``'s rule, `compare.cli.pose_graph_solve`)."""


@dataclass(frozen=True)
class VerifyOptions:
    """Everything ``slam-xcheck verify`` can be told besides its two files."""

    format: str | None = None
    """Problem format (``--format``); None: a course ``.npz``, or inferred (``.g2o``)."""
    ignore_tags: tuple[str, ...] = ()
    """Problem tags to skip."""
    convention: Convention = "gtsam"
    """Relative-pose residual the estimate is judged in: ``gtsam`` or ``g2o``."""
    estimate_format: str | None = None
    """Estimate format (`native.io.estimates.ESTIMATE_FORMATS`); None: from the file."""
    match: Match = "id"
    """Pair estimate poses with the problem's by ``id`` or by ``order``."""
    align: Align = "pose0"
    """Gauge fixing of the differences."""
    initial: Initial = "file"
    """Start of the optimum (pose graphs): ``file`` or ``chordal``."""
    model: Model | None = None
    """Course measurement model (default: from the file)."""
    prior: PriorWeight = "unit"
    """Course prior weight on pose 0."""
    ground_truth: str | None = None
    """Ground-truth file, or `compare.verify.ground_truth.BUILTIN` for a course file's own."""
    delta: int = 1
    """RPE pose-index delta."""


def is_pose_graph_file(path: str | Path, fmt: str | None) -> bool:
    """Whether ``path`` is read as a pose graph (a format given, or its suffix)."""
    return fmt is not None or Path(path).suffix.lower() in POSE_GRAPH_SUFFIXES


def load_problem(path: str | Path, options: VerifyOptions) -> PoseGraph | Dataset:
    """The problem of ``path``: a `PoseGraph` (`native.io.read`) or a course `Dataset`."""
    if is_pose_graph_file(path, options.format):
        from native import io

        return io.read(path, options.format, ignore_tags=options.ignore_tags)
    from native.schema.dataset import load

    return load(path, model=options.model)
