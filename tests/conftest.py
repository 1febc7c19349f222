"""Shared fixtures: where the course files are, and the project's own datasets.

The course files are never part of the repository. Tests read them from
``$SLAM_XCHECK_COURSE_DATA`` (CI sets it), else from ``../shared/data/course`` beside the
checkout. When ``SLAM_XCHECK_REQUIRE_COURSE_DATA=1`` (CI) a missing file is a failure;
otherwise the test is skipped with the reason.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

REPO = Path(__file__).resolve().parents[1]
DATA_DIR = REPO / "data"
COURSE_FILES = ("2d_linear", "2d_linear_loop", "2d_nonlinear")
LINEAR_COURSE_FILES = ("2d_linear", "2d_linear_loop")


def course_dir() -> Path:
    """Folder expected to hold the course ``.npz`` files."""
    env = os.environ.get("SLAM_XCHECK_COURSE_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data" / "course"


def course_path(name: str) -> Path:
    """Path of course file ``name`` (no suffix); fails in CI, skips elsewhere, when absent."""
    path = course_dir() / f"{name}.npz"
    if not path.is_file():
        reason = f"course file {path} not found (set SLAM_XCHECK_COURSE_DATA)"
        if os.environ.get("SLAM_XCHECK_REQUIRE_COURSE_DATA") == "1":
            pytest.fail(reason)
        pytest.skip(reason)
    return path


@pytest.fixture(params=COURSE_FILES)
def course_file(request: pytest.FixtureRequest) -> Path:
    """Each course file in turn."""
    return course_path(request.param)


@pytest.fixture(params=LINEAR_COURSE_FILES)
def linear_course_file(request: pytest.FixtureRequest) -> Path:
    """Each linear course file in turn."""
    return course_path(request.param)


@pytest.fixture
def nonlinear_course_file() -> Path:
    """The bearing-range course file."""
    return course_path("2d_nonlinear")
