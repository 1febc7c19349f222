"""Where the third-party planar SLAM files are: ``../shared/data/public`` beside the checkout
(or ``$SLAM_XCHECK_PUBLIC_DATA``) and the ``gtsam`` wheel's examples. Tests skip with the
reason when a file is absent; with ``SLAM_XCHECK_REQUIRE_PUBLIC_DATA=1`` (CI) a missing
public file fails instead."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import shared_file

PUBLIC_FILES = {
    # name: (format, ignore_tags, reference chi2 from the public README or None)
    "simulation-pose-landmark.g2o": ("g2o", (), 474.10371),
    "simulation-pose-pose.g2o": ("g2o", (), 8271.6994),
    "intel-freiburg.g2o": ("g2o", (), 359.97253),
    "intel-sesync.g2o": ("g2o", (), 45.004233),
    "manhattan-sesync.g2o": ("g2o", (), 3549.0411),
    "manhattanOlson3500.txt": ("isam", (), None),
}
GROUND_TRUTH = ("manhattanOlson3500_groundtruth.txt",)
"""Public files that are ground truth, not problems (iSAM format, noise-free edges)."""
GTSAM_EXAMPLES = {
    "example.graph": ("gtsam", (), None),
    "w100.graph": ("gtsam", ("EQUIV",), None),
    "pose2example.txt": ("g2o", (), None),
    "noisyToyGraph.txt": ("g2o", (), None),
    "w10000.graph": ("gtsam", ("EQUIV",), None),
    "victoria_park.txt": ("gtsam", (), None),
}
SMALL = (
    "simulation-pose-landmark.g2o",
    "simulation-pose-pose.g2o",
    "intel-freiburg.g2o",
    "intel-sesync.g2o",
    "example.graph",
    "w100.graph",
    "pose2example.txt",
    "noisyToyGraph.txt",
)
"""Files cheap enough for the default run (each well under a second per backend)."""


def data_path(name: str) -> Path:
    """Path of a public file or gtsam example; skips with the reason when absent."""
    if name in PUBLIC_FILES or name in GROUND_TRUTH:
        return shared_file("public", name)
    gtsam = pytest.importorskip("gtsam")
    try:
        return Path(gtsam.findExampleDataFile(name))
    except (RuntimeError, ValueError, FileNotFoundError) as exc:
        pytest.skip(f"gtsam example {name} not found: {exc}")


def spec(name: str) -> tuple[str, tuple[str, ...], float | None]:
    """``(format, ignore_tags, reference chi2)`` of a file."""
    return {**PUBLIC_FILES, **GTSAM_EXAMPLES}[name]
