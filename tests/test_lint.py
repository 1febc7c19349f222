"""The tree stays ``ruff`` clean (lint and format), checked where CI runs the tests."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _ruff() -> list[str]:
    exe = Path(sys.executable).with_name("ruff")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("ruff")
    if found is None:
        pytest.skip("ruff is not installed (pip install -e '.[test]')")
    return [found]


@pytest.mark.parametrize(
    "args", [["check", "."], ["format", "--check", "."]], ids=["lint", "format"]
)
def test_ruff_clean(args: list[str]) -> None:
    proc = subprocess.run([*_ruff(), *args], cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


MYPY_BASELINE = REPO / "tests" / "mypy_baseline.txt"
"""Known type errors outside native/ and slam_gtsam/, one ``path: message`` per line
(line numbers left out, so unrelated edits do not churn it). It may only shrink."""

STRICT_PACKAGES = ("native/", "slam_gtsam/")
"""Packages that must have no type error at all."""


def _mypy_errors() -> list[str]:
    exe = Path(sys.executable).with_name("mypy")
    if not exe.exists():
        pytest.skip("mypy is not installed (pip install -e '.[test]')")
    proc = subprocess.run(
        [str(exe), "--no-error-summary", "--hide-error-context", "--no-pretty"],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    if proc.returncode not in (0, 1) or proc.stderr.strip():
        pytest.fail(f"mypy did not run: {proc.stderr.strip() or proc.stdout[-2000:]}")
    errors = []
    for line in proc.stdout.splitlines():
        path, sep, rest = line.partition(":")
        if not sep or ": error: " not in line:
            continue  # notes belong to the error above them
        _, _, message = rest.partition(": error: ")
        # line numbers (also inside messages) are left out: edits elsewhere do not churn it
        errors.append(f"{path}: {re.sub(r'line [0-9]+', 'line N', message.strip())}")
    return sorted(errors)


def test_type_check() -> None:
    """mypy (pinned): zero errors in native/ and slam_gtsam/; elsewhere only baseline ones."""
    errors = _mypy_errors()
    strict = [e for e in errors if e.startswith(STRICT_PACKAGES)]
    assert not strict, "type errors in native/ or slam_gtsam/:\n" + "\n".join(strict)
    baseline = sorted(
        line for line in MYPY_BASELINE.read_text().splitlines() if line and line[0] != "#"
    )
    remaining = list(baseline)
    new = []
    for error in errors:
        if error in remaining:
            remaining.remove(error)
        else:
            new.append(error)
    assert not new, "new type errors (fix them; the baseline may only shrink):\n" + "\n".join(new)
    assert not remaining, (
        "fixed type errors still listed: remove them from tests/mypy_baseline.txt:\n"
        + "\n".join(remaining)
    )
