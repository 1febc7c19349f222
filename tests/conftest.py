"""Shared fixtures: where the course files are, and the project's own datasets.

The course files are never part of the repository. Tests read them from
``$SLAM_XCHECK_COURSE_DATA`` (CI sets it), else from ``../shared/data/course`` beside the
checkout. When ``SLAM_XCHECK_REQUIRE_COURSE_DATA=1`` (CI) a missing file is a failure;
otherwise the test is skipped with the reason.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import matplotlib
import pytest

matplotlib.use("Agg")

T = TypeVar("T")

_SESSION_CACHE: dict[str, tuple[bool, Any]] = {}


class CachedFailure(Exception):
    """An expensive computation that already failed in this session (not re-run)."""


def session_cache(key: str, compute: Callable[[], T]) -> T:
    """``compute()`` once per test session under ``key``; later calls return the same value.

    A ``compute`` that raised is remembered as well: every later call raises
    `CachedFailure` naming the first error at once, so a broken `run_matrix` fails its
    ~400 agreement cells in milliseconds instead of re-running for each.
    """
    if key not in _SESSION_CACHE:
        try:
            _SESSION_CACHE[key] = (True, compute())
        except Exception as exc:
            _SESSION_CACHE[key] = (False, exc)
            raise
    ok, value = _SESSION_CACHE[key]
    if not ok:
        raise CachedFailure(f"{key} already failed in this session: {value!r}") from value
    return value


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark the agreement suite (`tests/test_agreement_*.py`) ``agreement``: ``-m agreement``
    then selects exactly what ``-k agreement`` selects (every test name there contains it)."""
    for item in items:
        if item.path.name.startswith("test_agreement_"):
            item.add_marker(pytest.mark.agreement)


REPO = Path(__file__).resolve().parents[1]
DATA_DIR = REPO / "data"
COURSE_FILES = ("2d_linear", "2d_linear_loop", "2d_nonlinear")
LINEAR_COURSE_FILES = ("2d_linear", "2d_linear_loop")


def shared_dir(kind: str) -> Path:
    """Folder of the ``kind`` files of ``../shared/data`` (``course``, ``public``), or
    ``$SLAM_XCHECK_<KIND>_DATA``."""
    env = os.environ.get(f"SLAM_XCHECK_{kind.upper()}_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data" / kind


def shared_file(kind: str, name: str) -> Path:
    """Path of a ``kind`` file of ``../shared/data``: skips with the reason when absent, or
    fails where ``SLAM_XCHECK_REQUIRE_<KIND>_DATA=1`` (CI)."""
    path = shared_dir(kind) / name
    if not path.is_file():
        reason = f"{kind} file {path} not found (set SLAM_XCHECK_{kind.upper()}_DATA)"
        if os.environ.get(f"SLAM_XCHECK_REQUIRE_{kind.upper()}_DATA") == "1":
            pytest.fail(reason)
        pytest.skip(reason)
    return path


def course_dir() -> Path:
    """Folder expected to hold the course ``.npz`` files."""
    return shared_dir("course")


def course_path(name: str) -> Path:
    """Path of course file ``name`` (no suffix); fails in CI, skips elsewhere, when absent."""
    return shared_file("course", f"{name}.npz")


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
